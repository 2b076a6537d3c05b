"""Malformed clip files: each gives one line `mimicbench: error: FILE:LINE: what` and exit code 2.

The files are written here, in tmp_path, from a small valid clip (never from the shared files).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from bench.cli import main
from bench.clips import demo
from bench.clips.bvh import write_bvh


def valid_bvh(path: Path, frames: int = 4) -> list[str]:
    """A valid BVH (the demo skeleton, CMU names) with `frames` rows; returns its lines."""
    channels = [demo.ROOT_CHANNELS if p < 0 else demo.ROT_CHANNELS for p in demo.PARENTS]
    width = sum(len(c) for c in channels)
    rng = np.random.default_rng(0)
    data = rng.uniform(-20, 20, (frames, width))
    data[:, :3] = [0.0, 17.0, 0.0]
    end_sites = {demo.IDX[n]: np.array(v) / demo.UNIT_M for n, v in demo.END_SITES.items()}
    write_bvh(path, demo.NAMES, demo.PARENTS, demo.OFFSETS / demo.UNIT_M, channels, data, 1 / 60, end_sites, 4)
    return path.read_text().splitlines()


VALID_ASF = """\
:version 1.10
:name VICON
:units
  mass 1.0
  length 0.45
  angle deg
:root
   order TX TY TZ RX RY RZ
   axis XYZ
   position 0 0 0
   orientation 0 0 0
:bonedata
  begin
     id 1
     name lowerback
     direction 0 1 0
     length 2
     axis 0 0 0  XYZ
    dof rx ry rz
  end
:hierarchy
  begin
    root lowerback
  end
"""


def line_of(lines: list[str], prefix: str, nth: int = 0) -> int:
    hits = [i for i, ln in enumerate(lines, 1) if ln.strip().startswith(prefix)]
    return hits[nth]


def motion_row(lines: list[str], k: int) -> int:
    return line_of(lines, "Frame Time:") + 1 + k


def edit(lines: list[str], n: int, new: str | None) -> list[str]:
    out = list(lines)
    if new is None:
        del out[n - 1]
    else:
        out[n - 1] = new
    return out


# A case writes a file and returns (file, expected line, expected words[, the file the message names])


def _bvh(tmp: Path, mutate: Callable[[list[str]], tuple[list[str], int | None]], words: str, text_end: str = "\n"):
    lines = valid_bvh(tmp / "base.bvh")
    new, line = mutate(lines)
    path = tmp / "bad.bvh"
    path.write_text("\n".join(new) + text_end)
    return path, line, words


def case_empty(tmp: Path):
    path = tmp / "empty.bvh"
    path.write_text("")
    return path, 1, "empty"


def case_truncated_header(tmp: Path):
    return _bvh(tmp, lambda ls: (ls[:40], 40), "ends early")


def case_truncated_motion(tmp: Path):
    def cut(ls):
        n = motion_row(ls, 3)
        return ls[: n - 1] + [ls[n - 1][: len(ls[n - 1]) // 2]], n

    return _bvh(tmp, cut, "fewer than the")


def case_fewer_values(tmp: Path):
    def drop(ls):
        n = motion_row(ls, 1)
        return edit(ls, n, " ".join(ls[n - 1].split()[:-1])), n

    return _bvh(tmp, drop, "fewer than the")


def case_more_values(tmp: Path):
    def add(ls):
        n = motion_row(ls, 2)
        return edit(ls, n, ls[n - 1] + " 1.0"), n

    return _bvh(tmp, add, "more than the")


def case_frames_more_than_rows(tmp: Path):
    def frames(ls):
        n = line_of(ls, "Frames:")
        return edit(ls, n, "Frames: 9"), len(ls)

    return _bvh(tmp, frames, "4 of the 9 frames")


def case_frames_fewer_than_rows(tmp: Path):
    def frames(ls):
        n = line_of(ls, "Frames:")
        return edit(ls, n, "Frames: 2"), motion_row(ls, 2)

    return _bvh(tmp, frames, "more MOTION rows")


def case_zero_frames(tmp: Path):
    def frames(ls):
        n = line_of(ls, "Frames:")
        return edit(ls, n, "Frames: 0")[: n + 1], n

    return _bvh(tmp, frames, "no frames")


def case_nan(tmp: Path):
    def nan(ls):
        n = motion_row(ls, 1)
        vals = ls[n - 1].split()
        vals[5] = "nan"
        return edit(ls, n, " ".join(vals)), n

    return _bvh(tmp, nan, "not finite")


def case_inf(tmp: Path):
    def inf(ls):
        n = motion_row(ls, 0)
        vals = ls[n - 1].split()
        vals[7] = "-inf"
        return edit(ls, n, " ".join(vals)), n

    return _bvh(tmp, inf, "not finite")


def case_absurd(tmp: Path):
    def big(ls):
        n = motion_row(ls, 3)
        vals = ls[n - 1].split()
        vals[4] = "1e30"
        return edit(ls, n, " ".join(vals)), n

    return _bvh(tmp, big, "absurdly large")


def case_non_numeric(tmp: Path):
    def word(ls):
        n = motion_row(ls, 2)
        vals = ls[n - 1].split()
        vals[10] = "12.5x"
        return edit(ls, n, " ".join(vals)), n

    return _bvh(tmp, word, "'12.5x' is not a number")


def case_unknown_channel(tmp: Path):
    def chan(ls):
        n = line_of(ls, "CHANNELS", 3)
        return edit(ls, n, ls[n - 1].replace("Yrotation", "Wrotation")), n

    return _bvh(tmp, chan, "unknown channel 'Wrotation'")


def case_duplicate_joint(tmp: Path):
    def dup(ls):
        n = line_of(ls, "JOINT RightLeg")
        return edit(ls, n, ls[n - 1].replace("RightLeg", "LeftLeg")), n

    return _bvh(tmp, dup, "duplicate joint name 'LeftLeg'")


def case_binary_junk(tmp: Path):
    path = tmp / "junk.bvh"
    path.write_bytes(b"HIERARCHY\nROOT Hips\n" + bytes(range(256)) * 4)
    return path, 3, "binary data"


def case_not_mocap(tmp: Path):
    path = tmp / "notes.bvh"
    path.write_text("Shopping list\n- eggs\n- milk\n")
    return path, 1, "not a BVH file"


def case_offset_not_number(tmp: Path):
    def off(ls):
        n = line_of(ls, "OFFSET", 2)
        return edit(ls, n, "\t\tOFFSET 1.0 abc 2.0"), n

    return _bvh(tmp, off, "'abc' is not a number")


def case_bad_frame_time(tmp: Path):
    def ft(ls):
        n = line_of(ls, "Frame Time:")
        return edit(ls, n, "Frame Time: 0"), n

    return _bvh(tmp, ft, "not a usable frame time")


def case_channel_count(tmp: Path):
    def cc(ls):
        n = line_of(ls, "CHANNELS", 2)
        return edit(ls, n, "\t\tCHANNELS 3 Zrotation Yrotation"), n

    return _bvh(tmp, cc, "declares 3 channels but lists 2")


def case_unknown_skeleton(tmp: Path):
    def rename(ls):
        return [ln.replace("LeftForeArm", "Lfa").replace("RightForeArm", "Rfa") for ln in ls], None

    return _bvh(tmp, rename, "cannot map the canonical joints left_elbow, right_elbow")


def case_asf_without_amc(tmp: Path):
    path = tmp / "07.asf"
    path.write_text(VALID_ASF)
    return path, None, "skeleton without motion"


def case_amc_without_asf(tmp: Path):
    path = tmp / "08_01.amc"
    path.write_text(":FULLY-SPECIFIED\n:DEGREES\n1\nroot 0 0 0 0 0 0\nlowerback 0 0 0\n")
    return path, None, "no ASF skeleton"


def case_amc_lacks_asf_bone(tmp: Path):
    (tmp / "09.asf").write_text(VALID_ASF)
    path = tmp / "09_01.amc"
    path.write_text(":FULLY-SPECIFIED\n:DEGREES\n1\nroot 0 17 0 0 0 0\nlowerback 0 0 0\n2\nroot 0 17 0 0 0 0\n")
    return path, 6, "frame 2 lacks lowerback"


def case_amc_unknown_bone(tmp: Path):
    (tmp / "10.asf").write_text(VALID_ASF)
    path = tmp / "10_01.amc"
    path.write_text(":FULLY-SPECIFIED\n:DEGREES\n1\nroot 0 17 0 0 0 0\nlowerback 0 0 0\ntail 1 2\n")
    return path, 6, "'tail' is not a bone of"


def case_amc_value_count(tmp: Path):
    (tmp / "11.asf").write_text(VALID_ASF)
    path = tmp / "11_01.amc"
    path.write_text(":FULLY-SPECIFIED\n:DEGREES\n1\nroot 0 17 0 0 0 0\nlowerback 0 0\n")
    return path, 5, "2 values, the ASF declares 3"


def case_asf_unknown_bone_in_hierarchy(tmp: Path):
    (tmp / "12.asf").write_text(VALID_ASF.replace("root lowerback", "root lowerback upperback"))
    path = tmp / "12_01.amc"
    path.write_text(":FULLY-SPECIFIED\n:DEGREES\n1\nroot 0 17 0 0 0 0\nlowerback 0 0 0\n")
    return path, 23, "unknown bone 'upperback'", tmp / "12.asf"


def case_missing_file(tmp: Path):
    return tmp / "nothing_here.bvh", None, "no such file"


def case_wrong_extension(tmp: Path):
    path = tmp / "clip.fbx"
    path.write_bytes(b"Kaydara FBX Binary  \x00\x1a\x00")
    return path, None, "expected .bvh or .amc"


CASES = {name[5:]: fn for name, fn in sorted(globals().items()) if name.startswith("case_")}


def test_the_base_file_is_valid(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    valid_bvh(tmp_path / "ok.bvh")
    assert main(["clips", "info", str(tmp_path / "ok.bvh")]) == 0
    assert "cmu_mb" in capsys.readouterr().out


def test_asf_option_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "14_01.amc").write_text(":FULLY-SPECIFIED\n:DEGREES\n1\nroot 0 0 0 0 0 0\n")
    assert main(["clips", "info", str(tmp_path / "14_01.amc"), "--asf", str(tmp_path / "14.asf")]) == 2
    assert capsys.readouterr().err == f"mimicbench: error: {tmp_path / '14.asf'}: no such file\n"
    valid_bvh(tmp_path / "ok.bvh")
    assert main(["clips", "info", str(tmp_path / "14_01.amc"), "--asf", str(tmp_path / "ok.bvh")]) == 2
    assert "not an ASF skeleton file" in capsys.readouterr().err
    assert main(["clips", "info", str(tmp_path / "ok.bvh"), "--asf", str(tmp_path / "14.asf")]) == 2
    assert "goes with an .amc clip" in capsys.readouterr().err


def test_there_are_at_least_15_kinds() -> None:
    assert len(CASES) >= 15


@pytest.mark.parametrize("kind", sorted(CASES))
def test_bad_input(kind: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path, line, words, *reported = CASES[kind](tmp_path)
    code = main(["clips", "info", str(path), "--json"])
    captured = capsys.readouterr()
    err = captured.err
    assert code == 2, err
    assert captured.out == ""
    assert err.count("\n") == 1 and err.endswith("\n")
    assert err.startswith("mimicbench: error: ")
    assert "Traceback" not in err
    named = reported[0] if reported else path  # the file at fault (an AMC's ASF, say)
    where = f"{named}:{line}: " if line is not None else f"{named}: "
    assert err.startswith(f"mimicbench: error: {where}"), err
    assert words in err, err
