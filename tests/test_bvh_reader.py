"""The BVH reader and writer on files written here: FK by hand, round trip, what real files contain."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from bench.clips import demo, load_clip
from bench.clips.bvh import bvh_to_raw, read_bvh, write_bvh
from bench.clips.skeleton import forward_kinematics


def rot_x(a: float) -> np.ndarray:
    c, s = np.cos(np.radians(a)), np.sin(np.radians(a))
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def rot_y(a: float) -> np.ndarray:
    c, s = np.cos(np.radians(a)), np.sin(np.radians(a))
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = np.cos(np.radians(a)), np.sin(np.radians(a))
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


TWO_BONES = """HIERARCHY
ROOT base
{
\tOFFSET 0 0 0
\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
\tJOINT elbow
\t{
\t\tOFFSET 2 0 0
\t\tCHANNELS 3 Yrotation Zrotation Xrotation
\t\tEnd Site
\t\t{
\t\t\tOFFSET 0 3 0
\t\t}
\t}
}
MOTION
Frames: 2
Frame Time: .0083333
1 2 3 90 0 0 0 90 0
0.5 0 0 30 40 50 10 20 60
"""


def test_fk_two_bone_chain_by_hand(tmp_path: Path) -> None:
    path = tmp_path / "chain.bvh"
    path.write_text(TWO_BONES)
    bvh = read_bvh(path)
    assert bvh.fps == 120  # `.0083333`, no leading zero
    raw = bvh_to_raw(bvh)
    rot, pos = forward_kinematics(raw.parents, raw.local_rotations, raw.local_translations)
    # frame 0: root at (1,2,3) turned 90 deg about Z, so the elbow (2 along the root's x) is at
    # (1,4,3); the elbow turns 90 deg more about z: the tip (0,3,0) is turned 180 deg, to (0,-3,0).
    assert np.allclose(pos[0, 0], [1, 2, 3])
    assert np.allclose(pos[0, 1], [1, 4, 3])
    assert np.allclose(pos[0, 1] + rot[0, 1] @ [0, 3, 0], [1, 1, 3])
    # frame 1: channel order is the matrix product order (Z X Y for the root, Y Z X for the elbow)
    R0 = rot_z(30) @ rot_x(40) @ rot_y(50)
    R1 = rot_y(10) @ rot_z(20) @ rot_x(60)
    assert np.allclose(rot[1, 0], R0, atol=1e-12)
    assert np.allclose(rot[1, 1], R0 @ R1, atol=1e-12)
    assert np.allclose(pos[1, 1], [0.5, 0, 0] + R0 @ [2, 0, 0], atol=1e-12)
    assert np.allclose(pos[1, 1] + rot[1, 1] @ [0, 3, 0], [0.5, 0, 0] + R0 @ ([2, 0, 0] + R1 @ [0, 3, 0]))


def random_skeleton_file(path: Path, rng: np.random.Generator, T: int = 30) -> tuple[np.ndarray, list]:
    """The demo skeleton with random rotations and a different Euler order per joint."""
    orders = ["ZYX", "XYZ", "ZXY", "YXZ", "YZX", "XZY"]
    channels, rotations = [], []
    for j, p in enumerate(demo.PARENTS):
        order = orders[j % len(orders)]
        rot = tuple(f"{a}rotation" for a in order)
        channels.append(("Xposition", "Yposition", "Zposition", *rot) if p < 0 else rot)
        rotations.append(Rotation.random(T, random_state=int(rng.integers(1 << 30))).as_matrix())
    R = np.stack(rotations, axis=1)
    from bench.clips.bvh import rotation_channels

    cols = [np.tile([0.0, 17.0, 0.0], (T, 1))]
    for j, ch in enumerate(channels):
        cols.append(rotation_channels(R[:, j], [c for c in ch if c.endswith("rotation")]))
    data = np.concatenate(cols, axis=1)
    write_bvh(path, demo.NAMES, demo.PARENTS, demo.OFFSETS / demo.UNIT_M, channels, data, 1 / 60)
    return R, channels


def test_round_trip_rotations_1e9(tmp_path: Path) -> None:
    R, _ = random_skeleton_file(tmp_path / "rt.bvh", np.random.default_rng(1))
    raw = bvh_to_raw(read_bvh(tmp_path / "rt.bvh"))
    assert raw.dropped_frames == ()
    assert np.abs(raw.local_rotations - R).max() < 1e-9
    # and through the whole loader: non-root local rotations are kept as they are
    human = load_clip(tmp_path / "rt.bvh")
    assert np.abs(human.local_rotations[:, 1:] - R[:, 1:]).max() < 1e-9
    # write what was read, read it again
    bvh = read_bvh(tmp_path / "rt.bvh")
    write_bvh(
        tmp_path / "rt2.bvh", bvh.names, bvh.parents, bvh.offsets, [j.channels for j in bvh.joints], bvh.data, 1 / 60
    )
    again = bvh_to_raw(read_bvh(tmp_path / "rt2.bvh"))
    assert np.abs(again.local_rotations - R).max() < 1e-9


def test_position_channels_replace_offsets_and_dummy_root(tmp_path: Path) -> None:
    """Bandai style: a static dummy root, 6 channels on every joint, the positions repeating OFFSET."""
    text = (
        TWO_BONES.replace(
            "CHANNELS 3 Yrotation Zrotation Xrotation",
            "CHANNELS 6 Xposition Yposition Zposition Yrotation Zrotation Xrotation",
        )
        .replace("0 90 0\n", "2 0 0 0 90 0\n")
        .replace("10 20 60\n", "2 0 0 10 20 60\n")
    )
    path = tmp_path / "pos.bvh"
    path.write_text(text.replace("Frames: 2", "Frames:\t2").replace("Frame Time: .0083333", "Frame Time:\t8.3333e-3"))
    raw = bvh_to_raw(read_bvh(path))
    _, pos = forward_kinematics(raw.parents, raw.local_rotations, raw.local_translations)
    assert np.allclose(pos[0, 1], [1, 4, 3])  # 2 units, not 4: not OFFSET + position
    assert raw.fps == 120


def test_crlf_tabs_mixed_line_ends_and_exponents(tmp_path: Path) -> None:
    lines = TWO_BONES.splitlines()
    mixed = "\r\n".join(lines[:8]) + "\n" + "\n".join(lines[8:14]) + "\r\n" + "\r\n".join(lines[14:]) + "\r\n"
    mixed = mixed.replace("1 2 3 90", "1e0  2.0E+00\t3 9.0e1").replace("OFFSET 2 0 0", "OFFSET\t2.0 0 -0.0")
    (tmp_path / "a.bvh").write_text(TWO_BONES)
    (tmp_path / "b.bvh").write_bytes(mixed.encode())
    a, b = read_bvh(tmp_path / "a.bvh"), read_bvh(tmp_path / "b.bvh")
    assert np.array_equal(a.data, b.data) and np.array_equal(a.offsets, b.offsets)


def test_euler_wraps_are_unwrapped(tmp_path: Path) -> None:
    text = TWO_BONES.replace("Frames: 2", "Frames: 3").replace(
        "0.5 0 0 30 40 50 10 20 60\n", "0 0 0 179 0 0 0 0 0\n0 0 0 -179 0 0 0 0 0\n"
    )
    (tmp_path / "w.bvh").write_text(text)
    bvh = read_bvh(tmp_path / "w.bvh")
    assert bvh.data[2, 3] - bvh.data[1, 3] == -358  # as written
    assert bvh.unwrapped()[2, 3] == pytest.approx(181)  # continuous: 2 deg step
    raw = bvh_to_raw(bvh)
    step = Rotation.from_matrix(raw.local_rotations[1, 0].T @ raw.local_rotations[2, 0]).magnitude()
    assert np.degrees(step) == pytest.approx(2)


def _scaled_clip(path: Path, unit_m: float, up: str = "Y") -> None:
    """The demo skeleton in another length unit (and optionally Z-up), three frames."""
    R, root = demo.demo_motion(demo.DEMOS[0])
    R, root = R[100:103], root[100:103]
    offsets, end_sites = demo.OFFSETS.copy(), {demo.IDX[n]: np.array(v) for n, v in demo.END_SITES.items()}
    if up == "Z":  # the same body in a Z-up file: rotate everything by +90 deg about X
        A = rot_x(90)
        offsets = offsets @ A.T
        end_sites = {j: A @ v for j, v in end_sites.items()}
        R = A @ R @ A.T  # every joint frame expressed in the new axes
        root = root @ A.T
    from bench.clips.bvh import rotation_channels

    channels = [demo.ROOT_CHANNELS if p < 0 else demo.ROT_CHANNELS for p in demo.PARENTS]
    cols = [root / unit_m] + [rotation_channels(R[:, j], demo.ROT_CHANNELS) for j in range(R.shape[1])]
    ends = {j: v / unit_m for j, v in end_sites.items()}
    write_bvh(path, demo.NAMES, demo.PARENTS, offsets / unit_m, channels, np.concatenate(cols, 1), 1 / 60, ends)


@pytest.mark.parametrize(
    ("unit", "metres"), [("m", 1.0), ("cm", 0.01), ("mm", 0.001), ("inch", 0.0254), ("cmu", 0.0254 / 0.45)]
)
def test_units_detected(tmp_path: Path, unit: str, metres: float) -> None:
    _scaled_clip(tmp_path / "ref.bvh", 1.0)
    _scaled_clip(tmp_path / f"{unit}.bvh", metres)
    ref, human = load_clip(tmp_path / "ref.bvh"), load_clip(tmp_path / f"{unit}.bvh")
    assert human.units_to_m == pytest.approx(metres)
    assert np.abs(human.positions - ref.positions).max() < 1e-5


def test_z_up_file(tmp_path: Path) -> None:
    _scaled_clip(tmp_path / "y.bvh", 0.01)
    _scaled_clip(tmp_path / "z.bvh", 0.01, up="Z")
    y, z = load_clip(tmp_path / "y.bvh"), load_clip(tmp_path / "z.bvh")
    assert (y.up_axis, z.up_axis) == ("Y", "Z")
    assert np.abs(y.positions - z.positions).max() < 1e-6
    assert np.abs(y.global_rotations - z.global_rotations @ rot_x(90)[None, None]).max() < 1e-6


def test_cmu_tpose_row_dropped_only_when_it_is_one(tmp_path: Path) -> None:
    dm = demo.demo_clips_dir() / "demo_wave_two_arms.bvh"
    bvh = read_bvh(dm)
    assert bvh_to_raw(bvh).dropped_frames == (0,)  # the demo clips carry a CMU-style T-pose row 0
    _scaled_clip(tmp_path / "no_tpose.bvh", 0.01)
    human = load_clip(tmp_path / "no_tpose.bvh")
    assert human.dropped_frames == () and human.frames == human.file_frames == 3
