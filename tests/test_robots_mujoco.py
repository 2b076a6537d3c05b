"""The MuJoCo robots: compiled from the URDF, actuators, agreement with Pinocchio, standing.

Parametrised over every TOML in robots/, so a new robot file is tested with no new test code.
"""

from __future__ import annotations

import contextlib
import io
import json

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from bench.robots import load_robot, robot_names
from bench.robots.agreement import check, random_state, to_mujoco_state
from bench.robots.standing import signed_distance

NAMES = robot_names()
CONTRACT_KEYS = {
    "robot",
    "pinocchio",
    "mujoco",
    "max_body_mass_diff_kg",
    "max_inertia_diff",
    "inverse_dynamics_max_diff_nm",
    "upper_body_joints",
    "stands_10s",
    "standing_zmp_margin_m",
}


@pytest.fixture(scope="module", params=NAMES)
def checked(request: pytest.FixtureRequest) -> tuple[str, dict]:
    """`robots check NAME --json` through the CLI, once per robot."""
    from bench.cli import main

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(["robots", "check", request.param, "--json"]) == 0
    out = buf.getvalue()
    assert out.count("\n") == 1
    return request.param, json.loads(out)


def test_check_meets_the_issue(checked: tuple[str, dict]) -> None:
    name, rec = checked
    assert set(rec) == CONTRACT_KEYS
    robot = load_robot(name)
    assert rec["robot"] == name
    assert rec["upper_body_joints"] == list(robot.upper_joint_names)
    assert rec["pinocchio"]["nq"] == rec["mujoco"]["nq"] and rec["pinocchio"]["nv"] == rec["mujoco"]["nv"]
    assert rec["pinocchio"]["mass_kg"] == pytest.approx(rec["mujoco"]["mass_kg"], abs=1e-9)
    assert rec["max_body_mass_diff_kg"] < 1e-9
    assert rec["max_inertia_diff"] < 1e-9
    assert rec["inverse_dynamics_max_diff_nm"] < 1e-6
    assert rec["stands_10s"] is True
    assert rec["standing_zmp_margin_m"] > 0.03


@pytest.mark.parametrize("name", NAMES)
def test_compiled_model(name: str) -> None:
    robot = load_robot(name)
    m = robot.mj_model()
    assert m is not robot.mj_model()  # fresh each call
    assert m.opt.timestep == 0.001 and m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert m.nq == robot.full_model.nq and m.nv == robot.full_model.nv
    assert m.nu == 3 * len(robot.joint_names) and m.neq == 0
    assert m.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE and m.body(m.jnt_bodyid[0]).name == robot.pelvis
    assert set(robot.mj_joint_names) == set(robot.joint_names)
    np.testing.assert_array_equal(robot.mj.standing_qpos[3:7], [1, 0, 0, 0])  # wxyz, upright
    assert robot.mj.pelvis_body_id not in robot.mj.foot_body_ids
    assert {m.body(s.body).id for s in robot.soles} <= robot.mj.foot_body_ids
    assert robot.mj.dropped_meshes == ()
    assert m.nmesh > 0 and np.any(m.geom_group == 1)  # visual meshes kept
    names = [m.mesh(i).name for i in range(m.nmesh)]
    assert len(set(names)) == len(names)
    if not robot.joint_damping_in_replay:
        assert np.all(m.dof_damping == 0) and np.all(m.dof_frictionloss == 0)


@pytest.mark.parametrize("name", NAMES)
def test_actuator_force_ranges_are_effort_limits(name: str) -> None:
    robot = load_robot(name)
    m = robot.mj_model()
    for j, e in robot.effort.items():
        jid = robot.mj.joint_id[j]
        np.testing.assert_array_equal(m.jnt_actfrcrange[jid], [-e, e])
        assert m.jnt_actfrclimited[jid]
        for kind in ("pos", "vel", "ff"):
            a = m.actuator(f"{j}_{kind}")
            np.testing.assert_array_equal(a.forcerange, [-e, e])
            assert a.trnid[0] == jid
        assert m.actuator(f"{j}_pos").gainprm[0] == pytest.approx(robot.kp[j])
        assert m.actuator(f"{j}_vel").gainprm[0] == pytest.approx(robot.kd[j])


@pytest.mark.parametrize("name", NAMES)
def test_the_sum_of_the_three_actuators_saturates_at_the_effort(name: str) -> None:
    robot = load_robot(name)
    m = robot.mj_model()
    d = mujoco.MjData(m)
    d.qpos[:] = robot.mj.standing_qpos
    j = robot.upper_joint_names[0]
    e = robot.effort[j]
    q = d.qpos[robot.mj.qpos_adr[j]]
    # each actuator alone stays within the effort; their sum would be ~2 efforts and is clamped
    d.ctrl[robot.mj.act_pos[j]] = q + 0.8 * e / robot.kp[j]
    d.ctrl[robot.mj.act_ff[j]] = 0.9 * e
    mujoco.mj_forward(m, d)
    assert d.actuator_force[robot.mj.act_pos[j]] == pytest.approx(0.8 * e)
    assert d.qfrc_actuator[robot.mj.dof_adr[j]] == pytest.approx(e)


@pytest.mark.parametrize("name", NAMES)
def test_velocity_conventions_match_pinocchio(name: str) -> None:
    """Independent of mj_inverse: the pelvis and hand velocities agree after conversion."""
    robot = load_robot(name)
    m, full = robot.mj_model(), robot.full_model
    d, pd = mujoco.MjData(m), full.createData()
    q, v, _ = random_state(robot, np.random.default_rng(3))
    d.qpos[:], d.qvel[:], _ = to_mujoco_state(robot, m, q, v)
    mujoco.mj_forward(m, d)
    pin.forwardKinematics(full, pd, q, v)
    pin.updateFramePlacements(full, pd)
    for frame in (robot.pelvis, robot.keypoint_frames["right_hand"]):
        fid = full.getFrameId(frame)
        body = m.body(frame).id
        np.testing.assert_allclose(d.xpos[body], pd.oMf[fid].translation, atol=1e-10)
        res = np.zeros(6)  # [angular, linear] in the body frame
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_XBODY, body, res, 1)
        vel = pin.getFrameVelocity(full, pd, fid, pin.LOCAL)
        np.testing.assert_allclose(res[3:], vel.linear, atol=1e-9)
        np.testing.assert_allclose(res[:3], vel.angular, atol=1e-9)


@pytest.mark.parametrize("name", NAMES)
def test_no_self_contact_and_flat_feet_at_standing(name: str) -> None:
    robot = load_robot(name)
    m = robot.mj_model()
    d = mujoco.MjData(m)
    d.qpos[:] = robot.mj.standing_qpos
    mujoco.mj_forward(m, d)
    floor = robot.mj.floor_geom_id
    assert d.ncon > 0
    for c in d.contact[: d.ncon]:
        assert floor in (c.geom1, c.geom2)  # only the floor...
        other = c.geom2 if c.geom1 == floor else c.geom1
        assert m.geom_bodyid[other] in robot.mj.foot_body_ids  # ...and only the feet
    corners = np.array([d.site_xpos[s] for ids in robot.mj.sole_corner_sites.values() for s in ids])
    np.testing.assert_allclose(corners, robot.sole_points_world(robot.standing_q), atol=1e-12)


def test_signed_distance_known_answers() -> None:
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0.5]], dtype=float)
    assert signed_distance(np.array([0.5, 0.5]), square) == pytest.approx(0.5)
    assert signed_distance(np.array([0.9, 0.5]), square) == pytest.approx(0.1)
    assert signed_distance(np.array([1.5, 0.5]), square) == pytest.approx(-0.5)
    assert signed_distance(np.array([2.0, 2.0]), square) == pytest.approx(-np.sqrt(2))  # a corner, not an edge line


def test_check_detects_a_model_mismatch() -> None:
    """The agreement figures are not 0 by construction: a changed MuJoCo body mass shows."""
    from bench.robots.agreement import body_agreement, inverse_dynamics_diff

    robot = load_robot(NAMES[0])
    m = robot.mj_model()
    m.body_mass[m.body(robot.pelvis).id] += 0.5
    assert body_agreement(robot, m).max_mass_diff_kg == pytest.approx(0.5)
    assert inverse_dynamics_diff(robot, m, n_states=2) > 1.0
    assert check is not None


# --- contact pairs: what is excluded, and why (robots/README.md, [mujoco] exclude_*) ------------
def _body_pairs_in_contact(m: mujoco.MjModel, d: mujoco.MjData) -> set[tuple[str, str]]:
    mujoco.mj_collision(m, d)
    return {
        tuple(sorted((m.body(m.geom_bodyid[c.geom1]).name, m.body(m.geom_bodyid[c.geom2]).name)))
        for c in d.contact[: d.ncon]
    }


def _root(m: mujoco.MjModel, name: str) -> str:
    return m.body(int(m.body_weldid[m.body(name).id])).name


@pytest.mark.parametrize("name", NAMES)
def test_unreachable_pairs_cannot_touch_within_the_joint_ranges(name: str) -> None:
    from bench.robots.mjcf import range_clearance

    robot = load_robot(name)
    m = robot.mj_model()
    for a, b in robot.spec.mujoco.exclude_unreachable:
        c = range_clearance(m, robot.mj.standing_qpos, _root(m, a), _root(m, b))
        assert c.distance > 1e-3, f"{a}-{b} can touch at {dict(zip(c.joints, c.q, strict=True))}"


@pytest.mark.parametrize("name", NAMES)
def test_held_pairs_move_only_with_the_legs_and_are_apart_near_standing(name: str) -> None:
    """Every joint between the two bodies is a leg joint (held at the standing posture by the
    replay); the bodies are >= 1 cm apart at standing and still >= 5 mm apart with those joints
    -0.2, 0 or +0.2 rad off it, in every combination (the replays of the swing and of the slow
    dance clip move a held joint by at most 0.10 rad before any fall)."""
    import itertools

    from bench.robots.mjcf import body_distance, path_joints

    robot = load_robot(name)
    m = robot.mj_model()
    d = mujoco.MjData(m)
    legs = {m.joint(j).id for j in robot.leg_joint_names}
    for a, b in robot.spec.mujoco.exclude_held:
        ia, ib = m.body(_root(m, a)).id, m.body(_root(m, b)).id
        joints = path_joints(m, ia, ib)
        assert joints and set(joints) <= legs, f"{a}-{b}: a joint between them is not held"
        adr = m.jnt_qposadr[joints]
        for signs in itertools.product((-1.0, 0.0, 1.0), repeat=len(joints)):
            d.qpos[:] = robot.mj.standing_qpos
            d.qpos[adr] += 0.2 * np.array(signs)
            mujoco.mj_kinematics(m, d)
            dist = body_distance(m, d, ia, ib)
            assert dist > (0.01 if not any(signs) else 0.005), f"{a}-{b}: {dist:.4f} m at {signs}"


@pytest.mark.parametrize("name", NAMES)
def test_an_excluded_pair_posed_into_contact_reports_no_contact(name: str) -> None:
    """Hips driven to the posture where a held pair overlaps most: the geoms do overlap (negative
    distance) but MuJoCo reports no contact for the pair, while a pair the model keeps does."""
    from bench.robots.mjcf import body_distance, range_clearance

    robot = load_robot(name)
    if not robot.spec.mujoco.exclude_held:
        pytest.skip("the robot excludes no held pair")
    m = robot.mj_model()
    d = mujoco.MjData(m)
    a, b = (_root(m, x) for x in robot.spec.mujoco.exclude_held[0])
    c = range_clearance(m, robot.mj.standing_qpos, a, b)
    assert c.distance < -1e-3  # they can touch with the hips at their limits: only held apart
    d.qpos[:] = robot.mj.standing_qpos
    d.qpos[2] += 0.5  # off the floor
    for j, v in zip(c.joints, c.q, strict=True):
        d.qpos[m.joint(j).qposadr[0]] = v
    mujoco.mj_kinematics(m, d)
    assert body_distance(m, d, m.body(a).id, m.body(b).id) < -1e-3
    assert tuple(sorted((a, b))) not in _body_pairs_in_contact(m, d)


def _chest_and_upper_arm(robot, m: mujoco.MjModel) -> tuple[str, str] | None:
    """The rigid roots of the links the robot's TOML binds to the human chest and left upper arm
    ([retarget] bones): a pair the model keeps in contact (an arm swung into the torso)."""
    frames = {b: f for chain in robot.spec.retarget.get("chain", []) for b, f in chain.get("bones", {}).items()}
    if "chest" not in frames or "left_shoulder" not in frames:
        return None
    return _root(m, frames["chest"]), _root(m, frames["left_shoulder"])


@pytest.mark.parametrize("name", NAMES)
def test_a_kept_pair_posed_into_contact_collides(name: str) -> None:
    from bench.robots.mjcf import range_clearance

    robot = load_robot(name)
    m = robot.mj_model()
    d = mujoco.MjData(m)
    pair = _chest_and_upper_arm(robot, m)
    if pair is None:
        pytest.skip("the robot's TOML binds no link to the human chest and left shoulder")
    a, b = pair
    c = range_clearance(m, robot.mj.standing_qpos, a, b)
    assert c.distance < -1e-3
    d.qpos[:] = robot.mj.standing_qpos
    d.qpos[2] += 0.5
    for j, v in zip(c.joints, c.q, strict=True):
        d.qpos[m.joint(j).qposadr[0]] = v
    mujoco.mj_kinematics(m, d)
    assert tuple(sorted((a, b))) in _body_pairs_in_contact(m, d)


@pytest.mark.parametrize("name", NAMES)
def test_collision_geoms_moved_to_rigid_roots_keep_their_world_pose(name: str) -> None:
    """Every colliding mesh of MuJoCo's plain URDF import is in the robot's model, same mesh, same
    pose in the pelvis frame, at a random posture (the move onto rigid roots is exact)."""
    from bench.robots.mjcf import _lock, urdf_for_mujoco

    robot = load_robot(name)
    ours = robot.mj_model()
    # MuJoCo's plain import of the same URDF, with the same joints locked (a joint locked at a
    # nonzero angle moves the geoms after it) and so without the mimic equalities on them
    plain_spec = mujoco.MjSpec.from_string(urdf_for_mujoco(robot)[0])
    for eq in list(plain_spec.equalities):
        plain_spec.delete(eq)
    for joint, value in robot.locked_q.items():
        _lock(plain_spec, joint, value)
    raw = plain_spec.compile()
    rng = np.random.default_rng(3)
    q = {j: rng.uniform(*ours.jnt_range[ours.joint(j).id]) for j in robot.joint_names}

    def poses(m: mujoco.MjModel) -> list[tuple[int, np.ndarray, np.ndarray]]:
        d = mujoco.MjData(m)
        for j, v in q.items():
            d.qpos[m.joint(j).qposadr[0]] = v
        mujoco.mj_kinematics(m, d)
        p = m.body(robot.pelvis).id
        R0 = d.xmat[p].reshape(3, 3)
        out = []
        for g in range(m.ngeom):
            if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH and (m.geom_contype[g] or m.geom_conaffinity[g]):
                pos = R0.T @ (d.geom_xpos[g] - d.xpos[p])
                out.append((int(m.mesh_vertnum[m.geom_dataid[g]]), pos, R0.T @ d.geom_xmat[g].reshape(3, 3)))
        return out

    mine, plain = poses(ours), poses(raw)
    assert len(mine) == len(plain) > 10
    for nv, pos, R in plain:
        same = [x for x in mine if x[0] == nv and np.allclose(x[1], pos, atol=1e-9)]
        assert any(np.allclose(x[2], R, atol=1e-9) for x in same)
    left = [g for g in range(ours.ngeom) if ours.geom_contype[g] and ours.geom_bodyid[g]]
    # no colliding geom left on a welded link: the broad phase sees one body per rigid group
    assert not [g for g in left if ours.body_jntnum[ours.geom_bodyid[g]] == 0]


def test_without_self_collision_robot_geoms_touch_the_floor_only() -> None:
    import dataclasses

    from bench.robots.robot import Robot

    base = load_robot("g1")
    spec = dataclasses.replace(base.spec, mujoco=dataclasses.replace(base.spec.mujoco, self_collision=False))
    robot = Robot(spec)
    m = robot.mj_model()
    floor = m.geom("floor").id
    robot_geoms = [g for g in range(m.ngeom) if g != floor and (m.geom_contype[g] or m.geom_conaffinity[g])]
    assert len(robot_geoms) > 10
    for g1 in robot_geoms:
        assert (
            m.geom_contype[g1] & m.geom_conaffinity[floor]
            or m.geom_contype[floor] & m.geom_conaffinity[g1]
            or (m.body(m.geom_bodyid[g1]).id in robot.mj.foot_body_ids)
        )
        for g2 in robot_geoms:
            assert not (m.geom_contype[g1] & m.geom_conaffinity[g2])
