"""bench.reference on a synthetic human whose answer is known.

The "human" is a robot-shaped skeleton: its joints sit where a small inline-URDF humanoid's
joints are, its bones turn as that robot's links do when driven by known joint angles, but every
bone carries an arbitrary constant rotation of its local axes (as mocap files do) and the whole
body turns and moves in the world. The reference must give back the joint angles.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial.transform import Rotation

from bench.clips.human import HumanMotion
from bench.errors import BadInput
from bench.ik import Keypoints
from bench.problem import KEYPOINTS, Limits
from bench.reference import anatomical_frames, build_problem, reference_joints, reference_keypoints, retarget_spec


def _inertial(m=1.0):
    return (
        f'<inertial><mass value="{m}"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>'
    )


def _joint(name, parent, child, xyz, axis):
    return (
        f'<joint name="{name}" type="revolute"><parent link="{parent}"/><child link="{child}"/>'
        f'<origin xyz="{xyz}"/><axis xyz="{axis}"/><limit lower="-10" upper="10" effort="50" velocity="10"/></joint>'
    )


def _fixed(name, parent, child, xyz):
    return (
        f'<joint name="{name}" type="fixed"><parent link="{parent}"/><child link="{child}"/>'
        f'<origin xyz="{xyz}"/></joint>'
    )


def toy_urdf() -> str:
    """Zero posture = the human T-pose: arms out along +-Y, elbow hinges vertical (flexion forward)."""
    links, joints = ["pelvis", "torso_1_link", "chest_link", "head_1_link", "head_link", "head_top"], []
    joints += [_joint("torso_1", "pelvis", "torso_1_link", "0 0 0.1", "0 0 1")]
    joints += [_joint("torso_2", "torso_1_link", "chest_link", "0 0 0", "0 1 0")]
    joints += [_joint("head_1", "chest_link", "head_1_link", "0 0 0.4", "0 0 1")]
    joints += [_joint("head_2", "head_1_link", "head_link", "0 0 0", "0 1 0")]
    joints += [_fixed("head_top_j", "head_link", "head_top", "0 0 0.15")]
    for side, s in (("l", 1), ("r", -1)):
        names = [f"{side}_sh1_link", f"{side}_sh2_link", f"{side}_upper", f"{side}_fore", f"{side}_twist",
                 f"{side}_wr1_link", f"{side}_hand", f"{side}_hand_tip"]  # fmt: skip
        links += names
        joints += [_joint(f"{side}_sh1", "chest_link", names[0], f"0 {0.2 * s} 0.35", "1 0 0")]
        joints += [_joint(f"{side}_sh2", names[0], names[1], "0 0 0", "0 0 1")]
        joints += [_joint(f"{side}_sh3", names[1], names[2], "0 0 0", "0 1 0")]
        joints += [_joint(f"{side}_elbow", names[2], names[3], f"0 {0.3 * s} 0", f"0 0 {-s}")]
        joints += [_joint(f"{side}_twist", names[3], names[4], "0 0 0", "0 1 0")]
        joints += [_joint(f"{side}_wr1", names[4], names[5], f"0 {0.25 * s} 0", "1 0 0")]
        joints += [_joint(f"{side}_wr2", names[5], names[6], "0 0 0", "0 0 1")]
        joints += [_fixed(f"{side}_tip_j", names[6], names[7], f"0 {0.08 * s} 0")]
    body = "".join(f'<link name="{n}">{_inertial()}</link>' for n in links)
    return f'<?xml version="1.0"?><robot name="toy">{body}{"".join(joints)}</robot>'


def toy_retarget() -> dict:
    arm = {
        side: {
            "name": f"{side}_arm",
            "joints": [f"{s}_{j}" for j in ("sh1", "sh2", "sh3", "elbow", "twist", "wr1", "wr2")],
            "bones": {f"{side}_shoulder": f"{s}_upper", f"{side}_elbow": f"{s}_fore", f"{side}_wrist": f"{s}_hand"},
            "weights": {f"{side}_wrist": 0.5},
        }
        for side, s in (("left", "l"), ("right", "r"))
    }
    return {
        "tpose": {},
        "chain": [
            {"name": "torso", "joints": ["torso_1", "torso_2"], "bones": {"chest": "chest_link"}},
            {"name": "head", "joints": ["head_1", "head_2"], "bones": {"head": "head_link"}},
            arm["left"],
            arm["right"],
        ],
        "scale": {
            "head": {"robot": ["torso_1_link", "head_link"], "human": ["spine", "head"]},
            "right_hand": {
                "robot": ["r_sh1_link", "r_fore", "r_hand", "r_hand_tip"],
                "human": ["right_shoulder", "right_elbow", "right_wrist", "right_tip"],
            },
            "left_hand": {
                "robot": ["l_sh1_link", "l_fore", "l_hand", "l_hand_tip"],
                "human": ["left_shoulder", "left_elbow", "left_wrist", "left_tip"],
            },
        },
    }  # fmt: skip


@pytest.fixture(scope="module")
def toy():
    model = pin.buildModelFromXML(toy_urdf())
    names = tuple(model.names[1:])
    n = len(names)
    return SimpleNamespace(
        name="toy",
        spec=SimpleNamespace(retarget=toy_retarget()),
        upper_model=model,
        upper_joint_names=names,
        limits=Limits(-10 * np.ones(n), 10 * np.ones(n), 10 * np.ones(n), 50 * np.ones(n)),
        upper_rest_q=np.zeros(n),
        keypoint_frames={"head": "head_link", "right_hand": "r_hand_tip", "left_hand": "l_hand_tip"},
    )


def known_angles(names, s: np.ndarray) -> np.ndarray:
    """Joint angles on a time grid s symmetric about 0. Joints whose bone has no second point in
    the human (head, hand) get trajectories whose mean twist about the parent is nil (odd / even in
    s): the reference takes the clip's mean twist of such a bone as neutral, so that is the truth."""
    q = np.zeros((len(s), len(names)))
    w = np.pi  # one period over s in [-1, 1]
    traj = {
        "torso_1": 0.4 * np.sin(w * s), "torso_2": 0.2 + 0.15 * np.sin(2 * w * s),
        "head_1": 0.5 * np.sin(w * s), "head_2": 0.2 * np.cos(w * s),
        "sh1": 0.3 * np.sin(w * s) - 0.2, "sh2": 0.5 * np.sin(2 * w * s) + 0.3, "sh3": 0.6 * np.cos(w * s),
        "elbow": 1.0 + 0.6 * np.sin(w * s), "twist": 0.7 * np.sin(w * s),
        "wr1": 0.4 * np.sin(2 * w * s), "wr2": 0.3 * np.cos(w * s),
    }  # fmt: skip
    for j, name in enumerate(names):
        key = name.split("_", 1)[1] if name[:2] in ("l_", "r_") else name
        q[:, j] = traj[key] * (1.0 if not name.startswith("r_") else 0.8)
    return q


def synthetic_human(toy, q: np.ndarray, times: np.ndarray, seed: int = 0) -> HumanMotion:
    model = toy.upper_model
    data = model.createData()
    # human joint -> (robot frame carrying its rotation, robot frame at its position)
    bind = {
        "pelvis": ("pelvis", "pelvis"), "spine": ("torso_1_link", "torso_1_link"),
        "chest": ("chest_link", "chest_link"), "neck": ("chest_link", "head_1_link"),
        "head": ("head_link", "head_link"),
        "left_hip": ("pelvis", None), "right_hip": ("pelvis", None),
    }  # fmt: skip
    for side, s in (("left", "l"), ("right", "r")):
        bind[f"{side}_shoulder"] = (f"{s}_upper", f"{s}_upper")
        bind[f"{side}_elbow"] = (f"{s}_fore", f"{s}_fore")
        bind[f"{side}_wrist"] = (f"{s}_hand", f"{s}_hand")
        bind[f"{side}_tip"] = (f"{s}_hand", f"{s}_hand_tip")
    names = tuple(bind)
    parents = {"pelvis": None, "spine": "pelvis", "chest": "spine", "neck": "chest", "head": "neck"}
    parents |= {"left_hip": "pelvis", "right_hip": "pelvis"}
    for side in ("left", "right"):
        parents |= {f"{side}_shoulder": "chest", f"{side}_elbow": f"{side}_shoulder"}
        parents |= {f"{side}_wrist": f"{side}_elbow", f"{side}_tip": f"{side}_wrist"}
    axes = Rotation.random(len(names), random_state=seed).as_matrix()  # the file's own local axes
    T = len(times)
    G = np.empty((T, len(names), 3, 3))
    P = np.empty((T, len(names), 3))
    head_end = np.empty((T, 3))
    world = Rotation.from_rotvec(np.outer(np.sin(times), [0.3, -0.2, 1.0])).as_matrix()  # the body turns
    drift = np.outer(times, [0.5, 0.1, 0.0]) + [0.0, 0.0, 1.0]
    for t in range(T):
        pin.framesForwardKinematics(model, data, q[t])

        def place(frame):
            return data.oMf[model.getFrameId(frame)]

        for k, name in enumerate(names):
            rot_frame, pos_frame = bind[name]
            G[t, k] = world[t] @ place(rot_frame).rotation @ axes[k]
            if pos_frame is None:
                local = np.array([0.0, 0.1 if name.startswith("left") else -0.1, -0.05])
            else:
                local = place(pos_frame).translation
            P[t, k] = world[t] @ local + drift[t]
        head_end[t] = world[t] @ place("head_top").translation + drift[t]
    parent_idx = tuple(-1 if parents[n] is None else names.index(parents[n]) for n in names)
    local_rot = np.empty_like(G)
    for k, p in enumerate(parent_idx):
        local_rot[:, k] = G[:, k] if p < 0 else np.einsum("tji,tjk->tik", G[:, p], G[:, k])
    return HumanMotion(
        name="toy_clip", path=Path("toy.bvh"), format="bvh", fps=float((T - 1) / (times[-1] - times[0])),
        times=times - times[0], joint_names=names, parents=parent_idx, offsets=np.zeros((len(names), 3)),
        local_rotations=local_rot, global_rotations=G, positions=P, units_to_m=1.0, up_axis="Z",
        convention="synthetic", canonical={n: n for n in names}, file_frames=T,
        end_sites={"head": head_end},
    )  # fmt: skip


@pytest.fixture(scope="module")
def clip(toy):
    s = np.linspace(-1.0, 1.0, 241)  # 2 s at 120 fps, symmetric about its middle
    q = known_angles(toy.upper_joint_names, s)
    return q, synthetic_human(toy, q, s + 1.0)


def test_anatomical_frames_are_identity_in_the_t_pose(toy):
    names = toy.upper_joint_names
    s = np.linspace(-1, 1, 121)
    q = known_angles(names, s)
    q[60] = 0.0  # one frame in the robot's zero posture, which is the T-pose
    human = synthetic_human(toy, q, s + 1.0, seed=4)
    # the mean-twist bones (head, hands) are only exact up to the one altered frame's weight
    frames = anatomical_frames(human)
    F_pelvis = frames["pelvis"][60]
    for bone, F in frames.items():
        tol = 0.05 if bone in ("head", "left_wrist", "right_wrist") else 1e-9
        assert np.allclose(F_pelvis.T @ F[60], np.eye(3), atol=tol), bone


def test_reference_recovers_known_joint_angles(toy, clip):
    q_true, human = clip
    sol = reference_joints(human, toy)
    err = np.abs(sol.q - q_true)
    worst = np.unravel_index(np.argmax(err), err.shape)
    assert err.max() < 1e-3, f"{toy.upper_joint_names[worst[1]]} off by {err.max():.2e} at frame {worst[0]}"
    assert np.max(sol.residual_rad) < 1e-3


def test_reference_does_not_depend_on_the_files_local_axes(toy, clip):
    q_true, _ = clip
    s = np.linspace(-1.0, 1.0, 241)
    other = synthetic_human(toy, q_true, s + 1.0, seed=11)  # other random local axes
    assert np.max(np.abs(reference_joints(other, toy).q - q_true)) < 1e-3


def test_keypoints_are_the_scaled_human_limbs(toy, clip):
    q_true, human = clip
    P = reference_keypoints(human, toy, q_true)
    assert P.shape == (len(q_true), len(KEYPOINTS), 3)
    # same limb lengths on both sides: P_c is the robot's own keypoints
    model = toy.upper_model
    data = model.createData()
    for t in (0, 100, 240):
        pin.framesForwardKinematics(model, data, q_true[t])
        for k, kp in enumerate(KEYPOINTS):
            frame = toy.keypoint_frames[kp]
            assert np.allclose(P[t, k], data.oMf[model.getFrameId(frame)].translation, atol=1e-9), kp


def test_keypoints_scale_with_limb_length(toy, clip):
    q_true, human = clip
    P = reference_keypoints(human, toy, q_true)
    big = dataclasses.replace(human, positions=human.positions * 1.7, end_sites={"head": human.end_sites["head"] * 1.7})
    assert np.allclose(reference_keypoints(big, toy, q_true), P, atol=1e-9)  # a taller human, same P_c


def test_build_problem_fields(toy, clip):
    q_true, human = clip
    problem = build_problem(human, toy, sigma=5.0)
    assert problem.q_ref.shape == q_true.shape and problem.keypoints_ref.shape == (241, 3, 3)
    assert problem.sigma == 5.0 and problem.times[0] == 0.0
    assert np.allclose(problem.q_start, problem.q_ref[0], atol=2e-3)  # reachable: the optimum is q_c
    assert np.allclose(problem.q_end, problem.q_ref[-1], atol=2e-3)
    # the low-pass keeps a motion this slow (<= 1 Hz) intact
    assert np.max(np.abs(problem.q_ref - q_true)) < 5e-3


def test_a_robot_without_retarget_table_is_bad_input(toy, clip):
    _, human = clip
    bare = SimpleNamespace(**{**toy.__dict__, "spec": SimpleNamespace(retarget={})})
    with pytest.raises(BadInput, match="retarget"):
        reference_joints(human, bare)


def _subsampled(path, step, asf=None):
    from bench.clips import load_clip

    return load_clip(path, asf=asf).subsample(step)


@pytest.mark.parametrize("robot", ["talos", "g1"])
def test_bvh_and_asf_amc_of_one_trial_give_the_same_reference(clips_dir, asfamc_dir, robot):
    """CMU 02_05 as MotionBuilder BVH and as the original ASF/AMC: other local axes, other zero
    pose conventions, other skeleton (the BVH drops the thorax bone); the same q_c."""
    from bench.robots import load_robot

    rob = load_robot(robot)
    bvh = _subsampled(clips_dir / "cmu_02_05_punch_strike.bvh", 6)
    amc = _subsampled(asfamc_dir / "02_05.amc", 6, asf=asfamc_dir / "02.asf")
    n = min(bvh.frames, amc.frames)
    qb = reference_joints(bvh, rob).q[:n]
    qa = reference_joints(amc, rob).q[:n]
    diff = np.abs(qb - qa)
    assert np.median(diff) < 0.05, np.median(diff, axis=0)
    elbow = rob.upper_joint_names.index("arm_right_4_joint" if robot == "talos" else "right_elbow_joint")
    assert np.corrcoef(qb[:, elbow], qa[:, elbow])[0, 1] > 0.98


@pytest.mark.parametrize("robot", ["talos", "g1"])
def test_bandai_wave_raises_the_right_hand_only(clips_dir, robot):
    """Bandai's zero pose is not a T-pose (bones along local X, large constant rotations): the
    anatomical frames must still make the robot wave with its right hand, the left one hanging."""
    from bench.robots import load_robot

    rob = load_robot(robot)
    human = _subsampled(clips_dir / "bandai2_wave_right_hand_normal_001.bvh", 1)
    q = reference_joints(human, rob).q
    spec_frames = {s.keypoint: s.robot for s in retarget_spec(rob).scale}

    pts = {k: Keypoints(rob.upper_model, [f[0], f[-1]]).trajectory(q) for k, f in spec_frames.items() if k != "head"}
    right_lift = pts["right_hand"][:, 1, 2] - pts["right_hand"][:, 0, 2]  # hand height above the shoulder
    left_lift = pts["left_hand"][:, 1, 2] - pts["left_hand"][:, 0, 2]
    assert right_lift[0] < -0.2 and left_lift[0] < -0.2  # both arms hang at the start
    assert right_lift.max() > 0.1  # the right hand goes above the shoulder
    assert left_lift.max() < -0.2  # the left one never does
