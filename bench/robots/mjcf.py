"""The MuJoCo model of a robot, from the same URDF as its Pinocchio models, through `mujoco.MjSpec`.

What `build` does to the URDF, in order:
1. Mesh files: `package://NAME/rest` resolved against the spec's package folders (relative paths
   against the URDF's folder); formats MuJoCo cannot read (COLLADA .dae, ...) are converted with
   trimesh into `<cache>/meshes/` (.stl); a mesh that is missing or cannot be converted is dropped
   (recorded in `MjLayout.dropped_meshes`; dynamics come from <inertial>, never from geometry).
   Every mesh gets a unique name (its path under the package folder, plus the scale if not 1).
2. A `<mujoco><compiler discardvisual="false" fusestatic="false" strippath="false"
   inertiafromgeom="false" balanceinertia=.../></mujoco>` block is injected: visual geoms stay
   (group 1, no contact), fixed links stay bodies (the soles exist), inertias are the URDF's.
3. Mimic-joint equalities are deleted, then the locked joints: each child body is rotated (hinge)
   or moved (slide) to the locked value and welded to its parent, as Pinocchio's reduced model.
4. URDF joint damping/friction are zeroed unless `[mujoco] keep_joint_damping = true`
   (`Robot.joint_damping_in_replay`); armature = `[mujoco] armature` (0 by default, as Pinocchio).
5. A free joint `floating_base` on the pelvis (qpos [x y z, qw qx qy qz], qvel [v world, w local]),
   a floor plane (z = 0), a light.
6. Contacts: URDF collision geoms collide with the floor and with each other (contype = conaffinity
   = 3); on foot bodies they are replaced for the floor by one box per sole (`<sole>_sole`, the
   sole polygon's bounding rectangle, `sole_thickness` thick, bottom face on the sole plane) while
   still colliding with the robot (contype = conaffinity = 2). Each sole corner is a site
   `<sole>_sole_corner<k>`. The colliding geoms of a welded link move onto its rigid group's
   jointed body, same pose (one broad-phase body per group). Excluded pairs
   (`MjLayout.adjacent_body_pairs`): bodies in the same rigid group (welded together), in groups
   one joint apart, touching at the standing posture, or listed in `[mujoco] exclude_unreachable`
   (cannot touch within the joint ranges: `range_clearance`) and `exclude_held` (only leg joints
   between them, which the replay holds, apart at standing). With `self_collision = false` robot
   geoms touch only the floor.
7. Actuators, per actuated joint j (legs and upper body), plain names:
   `j_pos` position actuator, gain kp (ctrl = target angle, ctrlrange = joint range),
   `j_vel` velocity actuator, gain kd (ctrl = target velocity, ctrlrange = +-velocity limit),
   `j_ff`  motor (ctrl = feed-forward torque N.m, ctrlrange = +-effort).
   Each has forcerange = +-effort and the joint has actuatorfrcrange = +-effort, so MuJoCo clamps
   the SUM kp (q* - q) + kd (qd* - qd) + tau_ff to the effort limit (saturation is physical).
8. Options: timestep `[mujoco] timestep` (1 ms), implicitfast integrator, island discovery off.
"""

from __future__ import annotations

import hashlib
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple

import mujoco
import numpy as np

from bench.errors import BadInput
from bench.paths import cache_dir

if TYPE_CHECKING:
    from bench.robots.robot import Robot

FREE_JOINT = "floating_base"
FLOOR = "floor"
MUJOCO_MESH_SUFFIXES = {".stl", ".obj", ".msh"}


class MjLayout(NamedTuple):
    """Where a robot's parts are in its compiled MuJoCo model (ids index the MjModel arrays)."""

    joint_names: tuple[str, ...]  # actuated joints, MuJoCo qpos order
    qpos_adr: dict[str, int]  # joint -> index in qpos
    dof_adr: dict[str, int]  # joint -> index in qvel / qfrc
    joint_id: dict[str, int]
    act_pos: dict[str, int]  # joint -> actuator id of `<joint>_pos` (ctrl = target angle)
    act_vel: dict[str, int]  # joint -> actuator id of `<joint>_vel` (ctrl = target velocity)
    act_ff: dict[str, int]  # joint -> actuator id of `<joint>_ff` (ctrl = feed-forward N.m)
    free_joint: str  # the pelvis free joint; its qpos at 0..6 (wxyz), qvel at 0..5
    pelvis_body: str
    pelvis_body_id: int
    floor_geom_id: int
    sole_bodies: dict[str, str]  # sole name -> body name
    sole_geom_ids: dict[str, int]  # sole name -> its box geom (the floor contact)
    sole_corner_sites: dict[str, tuple[int, ...]]  # sole name -> site ids of its corners
    foot_body_ids: frozenset[int]  # sole bodies and everything welded below them ('fell' = others touch)
    robot_geom_ids: frozenset[int]  # geoms that can collide (robot side)
    adjacent_body_pairs: frozenset[tuple[int, int]]  # excluded from contact, (low id, high id)
    adjacent_body_names: frozenset[tuple[str, str]]  # the same pairs by body name (sorted names)
    standing_qpos: np.ndarray  # [nq] Robot.standing_q in MuJoCo order (quaternion wxyz)
    standing_ctrl: np.ndarray  # [nu] hold the standing posture: pos = q, vel = 0, ff = 0
    dropped_meshes: tuple[str, ...]  # mesh files that could not be read (their geoms are gone)

    def qpos_index(self, names: tuple[str, ...] | list[str]) -> np.ndarray:
        return np.array([self.qpos_adr[n] for n in names], dtype=int)

    def dof_index(self, names: tuple[str, ...] | list[str]) -> np.ndarray:
        return np.array([self.dof_adr[n] for n in names], dtype=int)

    def actuators(self, kind: str, names: tuple[str, ...] | list[str]) -> np.ndarray:
        """Actuator ids of `kind` ('pos', 'vel' or 'ff') for joints `names`."""
        table = {"pos": self.act_pos, "vel": self.act_vel, "ff": self.act_ff}[kind]
        return np.array([table[n] for n in names], dtype=int)


def build(robot: Robot) -> tuple[mujoco.MjSpec, mujoco.MjModel, MjLayout]:
    """The robot's MuJoCo spec, its compiled model and its layout (see the module docstring)."""
    xml, dropped = urdf_for_mujoco(robot)
    spec = _spec(robot, xml, exclude=())
    model = _compile(spec, robot)
    if robot.spec.mujoco.self_collision:
        touching = _touching_at_standing(robot, model)
        if touching:
            spec = _spec(robot, xml, exclude=touching)
            model = _compile(spec, robot)
    return spec, model, _layout(robot, model, dropped)


def _compile(spec: mujoco.MjSpec, robot: Robot) -> mujoco.MjModel:
    try:
        return spec.compile()
    except ValueError as exc:
        raise BadInput(f"MuJoCo cannot compile the robot: {exc}", robot.spec.path) from exc


# --- 1-2: the URDF text MuJoCo reads -------------------------------------------------------------
def urdf_for_mujoco(robot: Robot) -> tuple[str, tuple[str, ...]]:
    """The URDF with absolute, readable mesh paths and the compiler block; and the dropped meshes."""
    try:
        tree = ET.parse(robot.urdf_path)
    except (ET.ParseError, OSError) as exc:
        raise BadInput(f"cannot read URDF: {exc}", robot.urdf_path) from exc
    root = tree.getroot()
    for old in root.findall("mujoco"):
        root.remove(old)
    dropped = []
    for link in root.iter("link"):
        for kind in ("visual", "collision"):
            for elem in list(link.findall(kind)):
                mesh = elem.find("geometry/mesh")
                if mesh is None:
                    continue
                filename = mesh.get("filename", "")
                path = _readable_mesh(robot, filename)
                if path is None:
                    dropped.append(filename)
                    link.remove(elem)
                else:
                    mesh.set("filename", str(path))
    opts = robot.spec.mujoco
    block = ET.Element("mujoco")
    ET.SubElement(
        block,
        "compiler",
        {
            "discardvisual": "false",
            "fusestatic": "false",
            "strippath": "false",
            "inertiafromgeom": "false",
            "balanceinertia": "true" if opts.balance_inertia else "false",
            "angle": "radian",
        },
    )
    root.insert(0, block)
    return ET.tostring(root, encoding="unicode"), tuple(sorted(set(dropped)))


def resolve_mesh_path(robot: Robot, filename: str) -> Path:
    if filename.startswith("package://"):
        rest = filename[len("package://") :].lstrip("/")
        for folder in robot.spec.model.package_dirs:
            if (folder / rest).exists():
                return folder / rest
        return robot.spec.model.package_dirs[0] / rest
    if filename.startswith("file://"):
        return Path(filename[len("file://") :])
    path = Path(filename)
    return path if path.is_absolute() else robot.urdf_path.parent / path


def _readable_mesh(robot: Robot, filename: str) -> Path | None:
    path = resolve_mesh_path(robot, filename)
    if not path.is_file():
        return None
    if path.suffix.lower() in MUJOCO_MESH_SUFFIXES:
        return path
    return convert_mesh(path)


def convert_mesh(path: Path) -> Path | None:
    """A mesh MuJoCo cannot read (e.g. COLLADA) as STL in the cache; None if trimesh cannot read it."""
    key = hashlib.sha1(f"{path.resolve()}:{path.stat().st_mtime_ns}".encode()).hexdigest()[:16]
    out = cache_dir() / "meshes" / f"{path.stem}-{key}.stl"
    if out.is_file():
        return out
    try:
        import trimesh

        loaded = trimesh.load(str(path), force="mesh")
        if loaded.is_empty or len(loaded.faces) == 0:
            return None
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_suffix(".tmp.stl")
        loaded.export(str(tmp))
        tmp.replace(out)
        return out
    except Exception:  # noqa: BLE001 - any reader failure means "fall back": drop the geom
        return None


# --- 3-8: the spec ------------------------------------------------------------------------------
def _spec(robot: Robot, xml: str, exclude: tuple[tuple[str, str], ...]) -> mujoco.MjSpec:
    try:
        spec = mujoco.MjSpec.from_string(xml)
    except ValueError as exc:
        raise BadInput(f"MuJoCo cannot read the URDF: {exc}", robot.urdf_path) from exc
    opts = robot.spec.mujoco
    _unique_mesh_names(robot, spec)
    for eq in list(spec.equalities):
        spec.delete(eq)
    for name, value in robot.locked_q.items():
        _lock(spec, name, value)
    for joint in spec.joints:
        if joint.type == mujoco.mjtJoint.mjJNT_FREE:
            continue
        if not opts.keep_joint_damping:
            joint.damping = np.zeros(3)
            joint.frictionloss = 0.0
        joint.armature = opts.armature
    pelvis = spec.body(robot.pelvis)
    if pelvis is None:
        raise BadInput(f"model.pelvis: no body {robot.pelvis!r} in MuJoCo's URDF import", robot.spec.path)
    pelvis.add_freejoint(name=FREE_JOINT)
    _world(spec)
    _contacts(robot, spec)
    _collide_on_rigid_roots(spec)
    adjacent = {*_adjacent_names(spec), *exclude, *_listed_exclusions(robot, spec)}
    for a, b in sorted(adjacent):
        spec.add_exclude(bodyname1=a, bodyname2=b)
    _actuators(robot, spec)
    spec.option.timestep = opts.timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    # One kinematic tree: one constraint island whenever a contact is active, so island discovery
    # is pure overhead (~1.5 us a step) and the solution is the same.
    spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_ISLAND
    return spec


def _unique_mesh_names(robot: Robot, spec: mujoco.MjSpec) -> None:
    roots = [*robot.spec.model.package_dirs, robot.urdf_path.parent, cache_dir()]
    renamed: dict[str, str] = {}
    taken: set[str] = set()
    for mesh in spec.meshes:
        path = Path(mesh.file)
        rel = next((path.relative_to(r) for r in roots if path.is_relative_to(r)), Path(path.name))
        name = rel.with_suffix("").as_posix().replace("/", "__")
        scale = list(mesh.scale)
        if scale != [1.0, 1.0, 1.0]:
            name += "@" + "_".join(f"{s:g}" for s in scale)
        base, k = name, 1
        while name in taken:
            name, k = f"{base}#{k}", k + 1
        taken.add(name)
        renamed[mesh.name] = name
        mesh.name = name
    for geom in spec.geoms:
        if geom.meshname in renamed:
            geom.meshname = renamed[geom.meshname]


def _lock(spec: mujoco.MjSpec, name: str, value: float) -> None:
    joint = spec.joint(name)
    if joint is None:
        raise BadInput(f"locked joint {name!r} missing from MuJoCo's URDF import")
    body = joint.parent
    if value != 0.0:
        pos, axis = np.array(joint.pos), np.array(joint.axis) / np.linalg.norm(joint.axis)
        if joint.type == mujoco.mjtJoint.mjJNT_HINGE:
            rot = np.zeros(4)
            mujoco.mju_axisAngle2Quat(rot, axis, value)
            quat = np.zeros(4)
            mujoco.mju_mulQuat(quat, np.array(body.quat), rot)
            # rotating about the joint anchor `pos` (body frame) moves the body origin
            r = np.zeros(3)
            mujoco.mju_rotVecQuat(r, -pos, rot)
            shift = np.zeros(3)
            mujoco.mju_rotVecQuat(shift, pos + r, np.array(body.quat))
            body.pos = np.array(body.pos) + shift
            body.quat = quat
        elif joint.type == mujoco.mjtJoint.mjJNT_SLIDE:
            shift = np.zeros(3)
            mujoco.mju_rotVecQuat(shift, axis * value, np.array(body.quat))
            body.pos = np.array(body.pos) + shift
    spec.delete(joint)


def _world(spec: mujoco.MjSpec) -> None:
    tex = spec.add_texture(
        name="grid",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        rgb1=[0.2, 0.3, 0.4],
        rgb2=[0.1, 0.2, 0.3],
        width=512,
        height=512,
    )
    mat = spec.add_material(name="grid", texrepeat=[8, 8], reflectance=0.1)
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = tex.name
    spec.worldbody.add_geom(
        name=FLOOR, type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05], material="grid", contype=1, conaffinity=1
    )
    spec.worldbody.add_light(name="sun", pos=[0, 0, 4], dir=[0, 0, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)


def _contacts(robot: Robot, spec: mujoco.MjSpec) -> None:
    opts = robot.spec.mujoco
    # Bits: 1 = the floor. With self-collision every robot geom has contype = conaffinity = 3
    # (foot meshes 2: the soles touch the floor); without, contype 2 and conaffinity 1, so that two
    # robot geoms never pass MuJoCo's filter (c1 & a2 or c2 & a1) but a robot geom and the floor do.
    robot_type, robot_aff = (3, 3) if opts.self_collision else (2, 1)
    foot_bodies = {s.body for s in robot.soles}
    welded_feet = set(foot_bodies)
    for body in spec.bodies:  # bodies welded below a sole body belong to the foot
        b = body
        while b is not None and b.name != "world" and b.name not in foot_bodies and not list(b.joints):
            b = b.parent
        if b is not None and b.name in foot_bodies:
            welded_feet.add(body.name)
    for geom in spec.geoms:
        body = geom.parent
        if body.name == "world" or geom.contype == 0 and geom.conaffinity == 0:
            continue  # the floor, visual geoms
        if body.name in welded_feet:
            geom.contype = geom.conaffinity = 2 if opts.self_collision else 0
        else:
            geom.contype, geom.conaffinity = robot_type, robot_aff
        geom.friction = list(opts.friction)
    for sole in robot.soles:
        body = spec.body(sole.body)
        if body is None:
            raise BadInput(f"soles: no body {sole.body!r} in MuJoCo's URDF import", robot.spec.path)
        pts = np.array(sole.corners)
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        t = opts.sole_thickness
        body.add_geom(
            name=f"{sole.name}_sole",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[(hi[0] - lo[0]) / 2, (hi[1] - lo[1]) / 2, t / 2],
            pos=[(hi[0] + lo[0]) / 2, (hi[1] + lo[1]) / 2, lo[2] + t / 2],
            contype=3 if opts.self_collision else 2,
            conaffinity=3 if opts.self_collision else 1,
            friction=list(opts.friction),
            rgba=[0.8, 0.3, 0.2, 0.5],
            group=3,
        )
        for k, c in enumerate(sole.corners):
            body.add_site(name=f"{sole.name}_sole_corner{k}", pos=list(c), size=[0.005, 0, 0], group=3)


# The geom's own fields, read from what the installed MuJoCo's spec object offers (a fixed list broke
# when MuJoCo 4.1 removed `solmix`); its identity, place and frame are not copied: the copy gets its
# own pose and name, and `alt` (an alternative orientation) would override the quaternion.
_GEOM_NOT_COPIED = {"name", "pos", "quat", "alt", "frame", "classname", "plugin", "parent", "id", "signature"}


def _geom_fields() -> tuple[str, ...]:
    props = vars(mujoco.MjsGeom).items()
    return tuple(k for k, v in props if isinstance(v, property) and v.fset is not None and k not in _GEOM_NOT_COPIED)


_GEOM_ATTRS = _geom_fields()


def _collide_on_rigid_roots(spec: mujoco.MjSpec) -> None:
    """Moves every colliding geom of a body welded to its parent onto the body's rigid root (the
    first body up with a joint), at the same pose: the same surfaces in the same places, but one
    body in the broad phase per rigid group instead of one per link (Talos' welded gripper links:
    53 colliding bodies -> 35). Visual geoms, sites and the bodies themselves stay."""
    for geom in list(spec.geoms):
        body = geom.parent
        if body.name == "world" or geom.contype == 0 and geom.conaffinity == 0:
            continue
        root = _rigid_root(body)
        if root.name in ("world", body.name):
            continue
        pos, quat = np.array(geom.pos, dtype=float), np.array(geom.quat, dtype=float)
        b = body
        while b.name != root.name:  # geom pose in b's frame -> in b.parent's frame
            bq = np.array(b.quat, dtype=float)
            p = np.zeros(3)
            mujoco.mju_rotVecQuat(p, pos, bq)
            pos = np.array(b.pos, dtype=float) + p
            q = np.zeros(4)
            mujoco.mju_mulQuat(q, bq, quat)
            quat = q
            b = b.parent
        moved = root.add_geom()
        for attr in _GEOM_ATTRS:
            setattr(moved, attr, getattr(geom, attr))
        moved.pos, moved.quat = pos, quat
        name = geom.name
        spec.delete(geom)
        if name:
            moved.name = name


def _listed_exclusions(robot: Robot, spec: mujoco.MjSpec) -> set[tuple[str, str]]:
    """`[mujoco] exclude_unreachable` and `exclude_held` body pairs, on their rigid roots."""
    opts = robot.spec.mujoco
    pairs = set()
    for key, listed in (("exclude_unreachable", opts.exclude_unreachable), ("exclude_held", opts.exclude_held)):
        for a, b in listed:
            roots = []
            for name in (a, b):
                body = spec.body(name)
                if body is None:
                    raise BadInput(f"mujoco.{key}: no body {name!r} in MuJoCo's URDF import", robot.spec.path)
                roots.append(_rigid_root(body).name)
            if roots[0] == roots[1]:
                raise BadInput(f"mujoco.{key}: {a!r} and {b!r} are one rigid body", robot.spec.path)
            pairs.add(tuple(sorted(roots)))
    return pairs


def _rigid_root(body: mujoco.MjsBody) -> mujoco.MjsBody:
    """The first body up the tree (itself included) that has a joint: its rigid group."""
    b = body
    while b.name != "world" and not list(b.joints):
        b = b.parent
    return b


def _adjacent_names(spec: mujoco.MjSpec) -> set[tuple[str, str]]:
    """Body pairs in the same rigid group, or in groups one joint apart."""
    groups: dict[str, list[str]] = {}
    root_of = {}
    for body in spec.bodies:
        if body.name == "world":
            continue
        root = _rigid_root(body)
        root_of[body.name] = root.name
        groups.setdefault(root.name, []).append(body.name)
    pairs = set()
    for root, members in groups.items():
        parent_group = None
        if root != "world":
            parent = spec.body(root).parent
            parent_group = None if parent.name == "world" else root_of.get(parent.name)
        near = list(members) + (groups.get(parent_group, []) if parent_group else [])
        for a in members:
            for b in near:
                if a != b:
                    pairs.add(tuple(sorted((a, b))))
    return pairs


def _actuators(robot: Robot, spec: mujoco.MjSpec) -> None:
    effort = robot.effort
    lim = robot.full_limits
    for i, j in enumerate(robot.joint_names):
        joint = spec.joint(j)
        if joint is None:
            raise BadInput(f"joint {j!r} missing from MuJoCo's URDF import", robot.urdf_path)
        e = effort[j]
        joint.actfrcrange = [-e, e]
        joint.actfrclimited = mujoco.mjtLimited.mjLIMITED_TRUE
        joint.range = [lim.q_min[i], lim.q_max[i]]
        joint.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        common = {"target": j, "trntype": mujoco.mjtTrn.mjTRN_JOINT, "forcerange": [-e, e]}
        pos = spec.add_actuator(name=f"{j}_pos", **common)
        pos.set_to_position(kp=robot.kp[j])
        pos.ctrlrange = [lim.q_min[i], lim.q_max[i]]
        vel = spec.add_actuator(name=f"{j}_vel", **common)
        vel.set_to_velocity(kv=robot.kd[j])
        vel.ctrlrange = [-lim.qd_max[i], lim.qd_max[i]]
        ff = spec.add_actuator(name=f"{j}_ff", **common)
        ff.set_to_motor()
        ff.ctrlrange = [-e, e]
        for a in (pos, vel, ff):
            a.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
            a.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE


# --- standing: which bodies touch, the layout ------------------------------------------------------
def standing_qpos(robot: Robot, model: mujoco.MjModel) -> np.ndarray:
    """Robot.standing_q (pinocchio order, xyzw) as MuJoCo qpos (wxyz)."""
    q = robot.standing_q
    qpos = model.qpos0.copy()
    fj = model.joint(FREE_JOINT)
    a = int(fj.qposadr[0])
    qpos[a : a + 3] = q[:3]
    qpos[a + 3 : a + 7] = [q[6], q[3], q[4], q[5]]
    full = robot.full_model
    for j in robot.joint_names:
        qpos[int(model.joint(j).qposadr[0])] = q[full.joints[full.getJointId(j)].idx_q]
    return qpos


def _touching_at_standing(robot: Robot, model: mujoco.MjModel) -> tuple[tuple[str, str], ...]:
    data = mujoco.MjData(model)
    data.qpos[:] = standing_qpos(robot, model)
    data.qpos[2] += 0.05  # off the floor: only robot-robot contacts
    mujoco.mj_forward(model, data)
    floor = model.geom(FLOOR).id
    pairs = set()
    for c in data.contact[: data.ncon]:
        if floor in (c.geom1, c.geom2):
            continue
        b1, b2 = model.geom_bodyid[c.geom1], model.geom_bodyid[c.geom2]
        pairs.add(tuple(sorted((model.body(b1).name, model.body(b2).name))))
    return tuple(sorted(pairs))


class Clearance(NamedTuple):
    """The least distance (m) between two bodies' collision geoms as the joints between them move."""

    distance: float  # negative: penetration (the bodies can touch)
    joints: tuple[str, ...]  # the joints on the tree path between the bodies
    q: tuple[float, ...]  # their values at the least distance


def path_joints(model: mujoco.MjModel, a: int, b: int) -> list[int]:
    """Joint ids on the kinematic-tree path between bodies a and b (the free joint excluded)."""

    def up(x: int) -> list[int]:
        out = [x]
        while x:
            x = int(model.body_parentid[x])
            out.append(x)
        return out

    ua, ub = up(a), up(b)
    common = next(x for x in ua if x in ub)
    bodies = ua[: ua.index(common)] + ub[: ub.index(common)]
    joints = [j for x in bodies for j in range(model.body_jntadr[x], model.body_jntadr[x] + model.body_jntnum[x])]
    return [j for j in joints if model.jnt_type[j] != mujoco.mjtJoint.mjJNT_FREE]


def body_distance(model: mujoco.MjModel, data: mujoco.MjData, a: int, b: int, distmax: float = 0.5) -> float:
    """Least distance between the colliding geoms of bodies a and b at data's posture (needs
    mj_kinematics); `distmax` if they are farther apart."""

    def geoms(body: int) -> range:
        return range(model.body_geomadr[body], model.body_geomadr[body] + model.body_geomnum[body])

    def collides(g: int) -> bool:
        return bool(model.geom_contype[g] or model.geom_conaffinity[g])

    ga = [g for g in geoms(a) if collides(g)]
    gb = [g for g in geoms(b) if collides(g)]
    return min((mujoco.mj_geomDistance(model, data, g1, g2, distmax, None) for g1 in ga for g2 in gb), default=distmax)


def range_clearance(
    model: mujoco.MjModel, qpos: np.ndarray, body_a: str, body_b: str, points: int = 25, max_joints: int = 3
) -> Clearance:
    """Clearance of two bodies over the full ranges of the joints between them: a grid of `points`
    values per joint (at most `max_joints` joints), then a bounded Nelder-Mead search from the
    three closest grid postures (the grid alone can step over a touch). The other joints stay at
    `qpos` (they do not move the two bodies relative to each other)."""
    from scipy.optimize import minimize

    a, b = model.body(body_a).id, model.body(body_b).id
    joints = path_joints(model, a, b)
    if len(joints) > max_joints:
        raise ValueError(f"{body_a}-{body_b}: {len(joints)} joints apart (> {max_joints}); sample them otherwise")
    if not joints:
        raise ValueError(f"{body_a}-{body_b}: no joint between them")
    adr = np.array([model.jnt_qposadr[j] for j in joints])
    lo, hi = model.jnt_range[joints, 0], model.jnt_range[joints, 1]
    data = mujoco.MjData(model)

    def dist(q: np.ndarray) -> float:
        data.qpos[:] = qpos
        data.qpos[adr] = np.clip(q, lo, hi)
        mujoco.mj_kinematics(model, data)
        return body_distance(model, data, a, b)

    axes = [np.linspace(l, h, points) for l, h in zip(lo, hi, strict=True)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, len(joints))
    values = np.array([dist(q) for q in grid])
    best_q, best = grid[int(np.argmin(values))], float(values.min())
    bounds = list(zip(lo, hi, strict=True))
    for k in np.argsort(values)[:3]:
        res = minimize(dist, grid[k], method="Nelder-Mead", bounds=bounds, options={"xatol": 1e-4, "fatol": 1e-5})
        if res.fun < best:
            best, best_q = float(res.fun), np.clip(res.x, lo, hi)
    return Clearance(best, tuple(model.joint(j).name for j in joints), tuple(float(v) for v in best_q))


def _layout(robot: Robot, model: mujoco.MjModel, dropped: tuple[str, ...]) -> MjLayout:
    names = [model.joint(i).name for i in range(model.njnt) if model.joint(i).name in set(robot.joint_names)]
    names.sort(key=lambda n: int(model.joint(n).qposadr[0]))
    act = {k: {j: model.actuator(f"{j}_{k}").id for j in names} for k in ("pos", "vel", "ff")}
    foot_ids = set()
    sole_body_ids = {model.body(s.body).id for s in robot.soles}
    for b in range(model.nbody):
        c = b
        while c != 0 and c not in sole_body_ids and model.body_jntnum[c] == 0:
            c = model.body_parentid[c]
        if c in sole_body_ids:
            foot_ids.add(b)
    adjacent = set()
    for k in range(model.nexclude):
        sig = int(model.exclude_signature[k])
        a, b = sig >> 16, sig & 0xFFFF
        adjacent.add((min(a, b), max(a, b)))
    for b in range(1, model.nbody):  # MuJoCo's own parent-child filter
        p = int(model.body_parentid[b])
        if p != 0:
            adjacent.add((min(b, p), max(b, p)))
    floor = model.geom(FLOOR).id
    robot_geoms = frozenset(
        g for g in range(model.ngeom) if g != floor and (model.geom_contype[g] or model.geom_conaffinity[g])
    )
    qpos = standing_qpos(robot, model)
    ctrl = np.zeros(model.nu)
    for j in names:
        ctrl[act["pos"][j]] = qpos[int(model.joint(j).qposadr[0])]
    return MjLayout(
        joint_names=tuple(names),
        qpos_adr={j: int(model.joint(j).qposadr[0]) for j in names},
        dof_adr={j: int(model.joint(j).dofadr[0]) for j in names},
        joint_id={j: model.joint(j).id for j in names},
        act_pos=act["pos"],
        act_vel=act["vel"],
        act_ff=act["ff"],
        free_joint=FREE_JOINT,
        pelvis_body=robot.pelvis,
        pelvis_body_id=model.body(robot.pelvis).id,
        floor_geom_id=floor,
        sole_bodies={s.name: s.body for s in robot.soles},
        sole_geom_ids={s.name: model.geom(f"{s.name}_sole").id for s in robot.soles},
        sole_corner_sites={
            s.name: tuple(model.site(f"{s.name}_sole_corner{k}").id for k in range(len(s.corners))) for s in robot.soles
        },
        foot_body_ids=frozenset(foot_ids),
        robot_geom_ids=robot_geoms,
        adjacent_body_pairs=frozenset(adjacent),
        adjacent_body_names=frozenset(tuple(sorted((model.body(a).name, model.body(b).name))) for a, b in adjacent),
        standing_qpos=qpos,
        standing_ctrl=ctrl,
        dropped_meshes=dropped,
    )
