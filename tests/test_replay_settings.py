"""A suite's [replay] table: typed, checked with the file's line, one run per controller."""

from __future__ import annotations

from pathlib import Path

import pytest
from test_runner import _jobs, fake_method  # noqa: F401 - the fixture registers the fake method

from bench.errors import BadInput
from bench.suite import load_suite


def _suite_file(tmp_path: Path, replay: str) -> Path:
    path = tmp_path / "s.toml"
    path.write_text(f'robots = ["g1"]\n[methods.alm]\n\n[replay]\n{replay}\n')
    return path


@pytest.mark.parametrize(
    ("replay", "line", "message"),
    [
        ('controller = "nope"', 5, "unknown controller 'nope'"),
        ("hold_s = 1.0\nqvel0 = [1.0]", 6, "unknown [replay] setting 'qvel0'"),
        ("model = 1", 5, "unknown [replay] setting 'model'"),
        ("settle_s = -1", 5, "settle_s must be a finite number in [0, 60]"),
        ("hold_s = nan", 5, "hold_s must be a finite number"),
        ("hold_s = 1e9", 5, "hold_s must be a finite number"),
        ('controllers = ["held", "held"]', 5, "names one twice"),
        ('controller = "wbc"\nbalance = "cart-table"', 6, "give one of controller"),
    ],
)
def test_bad_replay_settings_name_the_line(tmp_path, replay, line, message):
    path = _suite_file(tmp_path, replay)
    with pytest.raises(BadInput) as err:
        load_suite(path)
    assert err.value.line == line and message in err.value.message


def test_each_controller_is_a_run_with_its_own_key(tmp_path, fake_method):  # noqa: F811
    jobs = _jobs(tmp_path, ["a"], methods='[methods.fake]\n[replay]\ncontrollers = ["held", "wbc"]\nhold_s = 0.5')
    assert [j.replay for j in jobs] == [{"hold_s": 0.5}, {"hold_s": 0.5, "controller": "wbc"}]
    assert len({j.run_key for j in jobs}) == 2 and len({j.stem for j in jobs}) == 2
    old = _jobs(tmp_path / "b", ["a"], methods='[methods.fake]\n[replay]\nbalance = "cart-table"')
    assert [j.replay for j in old] == [{"controller": "cart-table"}]
