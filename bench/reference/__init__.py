"""The reference every method imitates: q_c and P_c of the seed paper's eqs. (1)-(2), as a Problem.

- q_c (bench/reference/joints.py): robot joint angles whose links turn, relative to their
  parents, as the human's bones do, after aligning the human's canonical T-pose with the robot's
  `[retarget].tpose` (bone frames: bench/reference/anatomy.py). Not clipped to the limits: a soft
  penalty only picks the IK branch the robot can reach, and where a chain has lost it (at a
  singular posture) a branch search may make q_c jump (JointSolution.branch_switches, carried
  as Problem.branch_switches). The first frame is solved from the T-pose and from the rest
  posture, the better kept (a T-pose outside the limits is warned about at robot load).
- then, after the low-pass below, refined over the whole clip (bench/reference/temporal.py):
  where q_c would move a joint faster than 0.95 x its velocity limit (near a singular posture,
  e.g. Talos' hanging arm), the frames around are re-solved at once with the frame-to-frame steps
  bounded, changing the smoothed links' orientations where that buys the most speed. Robots that
  can follow the human are untouched (G1 on 11 of the 12 public clips).
- P_c (here): head and hands in the pelvis frame, scaled per limb: keypoint = robot anchor(q_c) +
  (human tip - human anchor) * robot limb length / human limb length, the human vector taken in
  the human's pelvis frame (e.g. hand = robot shoulder + (human wrist - human shoulder) x arm
  ratio). Lengths: the robot's at its T-pose, the human's median over the clip.
- Smoothing: q_c and P_c are low-passed (zero-phase 4th-order Butterworth, `smooth_hz`, 6 Hz by
  default; None keeps the raw frames). Mocap carries single-frame glitches (marker swaps) and
  millimetre jitter whose accelerations dominate a slow clip's: on cmu_05_12 (median hand speed
  0.14 m/s) with a 10 Hz cut-off, 75 % of the kinematic plan's acceleration power lay between 5
  and 15 Hz, and that alone took G1's rigid-body ZMP 7 cm out of its soles. About 6 Hz is the
  usual cut-off for marker data of human movement in biomechanics (D. A. Winter, Biomechanics
  and Motor Control of Human Movement); the plan check then measures the motion, not the marker noise.
- q_start / q_end: the eq. (1) optimum within the position limits at the first / last frame
  (what the kinematic baseline plays there), so that a method starting and ending at rest
  begins and ends on the reference's own posture instead of jumping from an unrelated one.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from bench.clips.human import HumanMotion
from bench.errors import BadInput
from bench.ik import FrameSolver, Keypoints
from bench.problem import KEYPOINTS, Problem
from bench.reference.anatomy import anatomical_frames
from bench.reference.joints import JointSolution, chain_tasks, effective_parent, solve_joints
from bench.reference.spec import RetargetSpec, parse_retarget
from bench.reference.temporal import orientation_residual, own_rotations, refine_joints
from bench.selfcollision import for_robot

if TYPE_CHECKING:
    from bench.robots import Robot

DEFAULT_SMOOTH_HZ = 6.0
DEFAULT_SIGMA = 10.0  # rad^2 per m^2: 1 cm of keypoint error weighs as 0.032 rad of joint error

__all__ = [
    "DEFAULT_SIGMA",
    "ReferenceWarning",
    "tpose_outside_limits",
    "warn_unreachable_tpose",
    "build_problem",
    "retarget_spec",
    "tpose_q",
    "reference_joints",
    "reference_keypoints",
    "anatomical_frames",
]


def retarget_spec(robot: Robot) -> RetargetSpec:
    return parse_retarget(robot.spec.retarget, robot.name, tuple(robot.upper_joint_names), dict(robot.keypoint_frames))


class ReferenceWarning(UserWarning):
    """A robot the reference can retarget to, but not as its TOML says (e.g. an unreachable T-pose)."""


def tpose_outside_limits(robot: Robot, spec: RetargetSpec | None = None) -> list[str]:
    """The upper-body joints whose `[retarget].tpose` angle is outside the robot's limits."""
    spec = spec or retarget_spec(robot)
    q, lim = tpose_q(robot, spec), robot.limits
    inside = (lim.q_min <= q) & (q <= lim.q_max)
    return [name for name, ok in zip(robot.upper_joint_names, inside, strict=True) if not ok]


def warn_unreachable_tpose(robot: Robot) -> None:
    """Warn (ReferenceWarning) naming the joints whose T-pose angle the robot cannot reach: its
    reference then starts from the rest posture (bench.reference.joints.solve_joints)."""
    import warnings

    if not robot.spec.retarget:
        return
    try:
        spec = retarget_spec(robot)
    except BadInput:
        return  # a malformed [retarget] is reported where the reference is built, as before
    lim = robot.limits
    names = list(robot.upper_joint_names)
    bad = [
        f"{j} {spec.tpose.get(j, 0.0):.3f} not in [{lim.q_min[names.index(j)]:.3f}, {lim.q_max[names.index(j)]:.3f}]"
        for j in tpose_outside_limits(robot, spec)
    ]
    if bad:
        warnings.warn(
            f"robots/{robot.name}.toml: the [retarget] T-pose is outside the joint limits ({'; '.join(bad)}); "
            "the reference starts from the rest posture",
            ReferenceWarning,
            stacklevel=2,
        )


def tpose_q(robot: Robot, spec: RetargetSpec) -> np.ndarray:
    q = np.zeros(len(robot.upper_joint_names))
    for joint, value in spec.tpose.items():
        q[robot.upper_joint_names.index(joint)] = value
    return q


class JointProblem(NamedTuple):
    """What the joint solver needs for one clip on one robot (bench.reference.joints)."""

    tasks: tuple  # ChainTask per chain, parents first
    rel: dict  # bone -> [T, 3, 3] anatomical rotation relative to its bound parent
    q_tpose: np.ndarray  # [J]
    q_init: np.ndarray  # [J] the T-pose, joints outside every chain at rest
    q_rest: np.ndarray  # [J]
    dt: float  # s between frames


def joint_problem(human: HumanMotion, robot: Robot, spec: RetargetSpec | None = None) -> JointProblem:
    spec = spec or retarget_spec(robot)
    q_t = tpose_q(robot, spec)
    bound = spec.bone_frames
    frames = anatomical_frames(human, tuple(bound))
    rel = {}
    for bone in bound:
        parent = effective_parent(bone, set(bound))
        parent_frames = frames["pelvis"] if parent is None else frames[parent]
        rel[bone] = np.einsum("tji,tjk->tik", parent_frames, frames[bone])
    tasks = chain_tasks(robot.upper_model, spec, q_t)
    q_init = q_t.copy()
    rest = np.asarray(robot.upper_rest_q, float)
    in_chain = np.zeros(len(q_t), bool)
    for task in tasks:
        in_chain[task.idx] = True
    q_init[~in_chain] = rest[~in_chain]  # joints no human bone drives stay at rest
    dt = float(human.duration_s / (human.frames - 1)) if human.frames > 1 else 1.0
    return JointProblem(tasks, rel, q_t, q_init, rest, dt)


def reference_joints(
    human: HumanMotion,
    robot: Robot,
    spec: RetargetSpec | None = None,
    smooth_hz: float | None = None,
    refine: bool = True,
) -> JointSolution:
    """q_c [T, J] for a clip on a robot (robot.upper_model order): the per-frame solve, low-passed
    (`smooth_hz`, None: not), then (`refine`) brought within the velocity limits with the least
    change of its own link orientations (bench.reference.temporal). residual_rad: against the human."""
    jp = joint_problem(human, robot, spec)
    lim = robot.limits
    model = robot.upper_model
    solution = solve_joints(
        model, jp.tasks, jp.rel, jp.q_tpose, q_init=jp.q_init, q_min=lim.q_min, q_max=lim.q_max, q_rest=jp.q_rest
    )
    q = lowpass(solution.q, 1.0 / jp.dt, smooth_hz)
    if refine:
        # targets: the smoothed solution's own rotations, not the raw human's (whose marker jitter
        # the low-pass removed); where it is within the limits it is kept exactly
        smoothed = solution._replace(q=q)
        q = refine_joints(model, jp.tasks, own_rotations(model, jp.tasks, q), smoothed, jp.q_tpose, jp.dt, lim).q
    if q is solution.q:
        return solution
    return solution._replace(q=q, residual_rad=orientation_residual(model, jp.tasks, jp.rel, q))


def reference_keypoints(
    human: HumanMotion, robot: Robot, q_ref: np.ndarray, spec: RetargetSpec | None = None
) -> np.ndarray:
    """P_c [T, 3, 3] (KEYPOINTS order) in the robot's pelvis frame."""
    spec = spec or retarget_spec(robot)
    model = robot.upper_model
    F_pelvis = anatomical_frames(human, ("pelvis",))["pelvis"]
    tpose = Keypoints(model, [f for s in spec.scale for f in s.robot]).positions(tpose_q(robot, spec))
    anchors = Keypoints(model, [s.robot[0] for s in spec.scale]).trajectory(q_ref)  # [T, K, 3]
    out = np.empty((len(q_ref), len(KEYPOINTS), 3))
    k0 = 0
    for k, s in enumerate(spec.scale):
        pts = tpose[k0 : k0 + len(s.robot)]
        k0 += len(s.robot)
        robot_len = float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1)))
        hp = np.stack([human.position(j) for j in s.human], axis=1)  # [T, n, 3]
        human_len = float(np.median(np.sum(np.linalg.norm(np.diff(hp, axis=1), axis=2), axis=1)))
        ratio = robot_len / human_len if human_len > 1e-6 else 0.0
        v = np.einsum("tji,tj->ti", F_pelvis, hp[:, -1] - hp[:, 0])  # in the human pelvis frame
        out[:, k] = anchors[:, k] + ratio * v
    return out


def lowpass(values: np.ndarray, fps: float, cutoff_hz: float | None) -> np.ndarray:
    """Zero-phase Butterworth low-pass along axis 0 (unchanged if the cutoff is None, at or above
    0.45 fps, or the clip is too short to pad)."""
    from scipy.signal import butter, sosfiltfilt

    if cutoff_hz is None or cutoff_hz >= 0.45 * fps or len(values) < 16:
        return values
    sos = butter(4, cutoff_hz, fs=fps, output="sos")
    return sosfiltfilt(sos, values, axis=0, padlen=min(len(values) - 1, 3 * int(fps / cutoff_hz)))


def build_problem(
    human: HumanMotion,
    robot: Robot,
    sigma: float = DEFAULT_SIGMA,
    smooth_hz: float | None = DEFAULT_SMOOTH_HZ,
) -> Problem:
    """The Problem for one clip on one robot (see the module docstring)."""
    spec = retarget_spec(robot)
    joints = reference_joints(human, robot, spec, smooth_hz=smooth_hz)
    q_ref = joints.q
    fps = float((human.frames - 1) / human.duration_s) if human.frames > 1 else 1.0
    P_ref = lowpass(reference_keypoints(human, robot, q_ref, spec), fps, smooth_hz)
    limits = robot.limits
    frames = tuple(robot.keypoint_frames[k] for k in KEYPOINTS)
    solver = FrameSolver(robot.upper_model, frames, limits.q_min, limits.q_max, sigma)
    q_start = solver.solve(q_ref[0], P_ref[0], q_ref[0], max_iterations=50).q
    q_end = solver.solve(q_ref[-1], P_ref[-1], q_ref[-1], max_iterations=50).q
    # self-collision is measured on every plan (bench.selfcollision, issue 16). The start and end
    # postures are not moved out of collision here: moving them alone put a step between them and
    # the clip's next frame (the kinematic plan then asked for 10-60x the torque limits).
    collision = for_robot(robot)
    return Problem(
        robot=robot.name,
        clip=human.name,
        model=robot.upper_model,
        joint_names=tuple(robot.upper_joint_names),
        limits=limits,
        times=np.asarray(human.times, float) - float(human.times[0]),
        q_ref=q_ref,
        keypoint_frames=frames,
        keypoints_ref=P_ref,
        sigma=float(sigma),
        q_start=q_start,
        q_end=q_end,
        branch_switches=joints.branch_switches,
        collision=collision,
        pelvis_z_ref=pelvis_height(human, robot, fps, smooth_hz),
    )


def pelvis_height(human: HumanMotion, robot: Robot, fps: float, smooth_hz: float | None) -> np.ndarray | None:
    """[T] the human's pelvis height from its first frame, scaled by the robot's standing pelvis
    height over the human's median one, low-passed as q_c (the seed's section VII keeps this
    vertical motion); None for a robot without a standing posture."""
    standing = getattr(robot, "standing_q", None)
    if standing is None:
        return None
    z = human.position("pelvis")[:, 2]
    scale = float(standing[2]) / max(float(np.median(z)), 1e-3)
    return lowpass((z - z[0]) * scale, fps, smooth_hz)
