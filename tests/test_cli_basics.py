"""The CLI's error contract: one line on stderr, exit code 2 for bad usage, no traceback."""

from __future__ import annotations

import pytest

from bench.cli import main


def test_usage_error_is_one_line_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["retarget", "nothing.bvh"])
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith("mimicbench: error: ")
    assert err.count("\n") == 1
    assert "Traceback" not in err


def test_unknown_method_setting_is_bad_input() -> None:
    import dataclasses

    import methods
    from bench.errors import BadInput

    @dataclasses.dataclass
    class FakeConfig:
        steps: int = 3
        tol: float = 1e-6
        mode: str = "a"
        fast: bool = False

    class Fake:
        name = "fake"
        Config = FakeConfig

    cfg = methods.make_config(Fake, ["steps=7", "tol=1e-3", "fast=yes"])
    assert (cfg.steps, cfg.tol, cfg.fast) == (7, 1e-3, True)
    with pytest.raises(BadInput, match="no setting 'bogus'"):
        methods.make_config(Fake, ["bogus=1"])
    with pytest.raises(BadInput, match="steps=x"):
        methods.make_config(Fake, ["steps=x"])
