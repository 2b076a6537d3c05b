"""Self-collision of a robot's upper-body motion: geometry, pairs, signed distances and their gradients.

Geometry: the URDF's <collision> elements, read by pinocchio (`buildGeomFromUrdf`) onto the
fixed-base model and reduced with it to the upper-body model (legs frozen at standing, as the
plan check and the methods see the robot); every mesh is replaced by its convex hull (coal /
qhull), which is what MuJoCo collides too, so that GJK/EPA give a signed distance (negative =
penetration depth) with witness points.

Pairs: ONE list, the MuJoCo model's (bench/robots/mjcf.py): two rigid groups (a link and the links
welded to it, named by the MuJoCo body that carries their geoms) may touch unless MuJoCo excludes
them (same or neighbouring group, touching at the standing posture, the robot TOML's
`[mujoco] exclude_unreachable` / `exclude_held` with their reasons). `all_pairs` is that list;
`pairs` the geometry pairs of it whose relative placement the upper-body joints change (the
others, e.g. thigh against thigh, stand still in every plan).

Distances: bounding spheres first (a lower bound of the distance, vectorised over samples), then
coal's GJK/EPA on the pairs the spheres cannot clear. Gradient of d = n . (p2 - p1) (n the unit
normal from body 1 to body 2, p1, p2 the witness points): n^T (J_2(p2) - J_1(p1)), J the
translational Jacobians of the witness points (frame Jacobians, LOCAL_WORLD_ALIGNED, shifted to
the points); tests/test_selfcollision.py checks it against finite differences.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
import pinocchio as pin

from bench.errors import BadInput

if TYPE_CHECKING:
    from bench.robots.robot import Robot


class PairDistance(NamedTuple):
    """Signed distances of some geometry pairs at one configuration."""

    distance: np.ndarray  # [P] m, negative = penetration depth
    gradient: np.ndarray | None  # [P, nv] d distance / d q
    point1: np.ndarray  # [P, 3] witness points (world = pelvis frame)
    point2: np.ndarray


class SelfCheck(NamedTuple):
    """Self-collision figures of a sampled trajectory."""

    min_distance_m: float  # least signed distance over samples and pairs (inf: no pair)
    pair: str  # "bodyA|bodyB" where it occurs ("" if none)
    time_index: int  # sample index where it occurs (-1 if none)
    colliding_fraction: float  # share of samples with some pair closer than 0
    narrow_calls: int  # exact distance evaluations the check needed
    penetrating: np.ndarray  # [n, 2] (sample index, pair) of the evaluated penetrations


class SelfCollision:
    """The upper-body model's collision geometry and self-collision pairs (see the module docstring).

    `geometry_model` holds one convex GeometryObject per URDF collision element, parented on the
    upper-body model's joints (0 = the pelvis and the frozen legs); its collision pairs are `pairs`.
    `body[g]` names geometry g's rigid group (its MuJoCo body); `all_pairs` the body pairs that can
    touch (the MuJoCo list); `pair_names[k]` = "bodyA|bodyB" of pair k.
    """

    def __init__(
        self, model: pin.Model, geometry_model: pin.GeometryModel, body: list[str], allowed: set, rest: np.ndarray
    ):
        self.model = model
        self.data = model.createData()
        self.geometry_model = geometry_model
        self.body = tuple(body)
        self.all_pairs = frozenset(allowed)
        gm = geometry_model
        self.joint = np.array([int(g.parentJoint) for g in gm.geometryObjects])
        pairs = []
        for a in range(gm.ngeoms):
            for b in range(a + 1, gm.ngeoms):
                key = tuple(sorted((body[a], body[b])))
                # on one joint (e.g. both on the frozen legs): a fixed distance, no plan changes it
                if key in allowed and self.joint[a] != self.joint[b]:
                    pairs.append((a, b))
        self.pairs = np.array(pairs, dtype=int).reshape(-1, 2)
        for a, b in self.pairs:
            gm.addCollisionPair(pin.CollisionPair(int(a), int(b)))
        self.geometry_data = pin.GeometryData(gm)
        for req in self.geometry_data.distanceRequests:
            req.enable_signed_distance = True
            # coal's defaults (1e-6) leave micrometre noise: too coarse for a gradient check
            req.gjk_tolerance = req.epa_tolerance = 1e-9
        self.pair_names = tuple("|".join(sorted((body[a], body[b]))) for a, b in self.pairs)
        self.pair_body = np.unique(np.array(self.pair_names, dtype=object), return_inverse=True)[1].astype(int)
        self.sphere_center, self.sphere_radius = _bounding_spheres(gm)
        self.sphere_local = [
            go.placement.actInv(c) for go, c in zip(gm.geometryObjects, self.sphere_center, strict=True)
        ]
        self.rest_q = np.asarray(rest, float)
        self.rest_distance = self.distances(self.rest_q).distance  # [P] at the rest posture

    @property
    def n_pairs(self) -> int:
        return len(self.pairs)

    # --- one configuration ------------------------------------------------------------------
    def distances(self, q: np.ndarray, pair_ids: np.ndarray | None = None, gradient: bool = False) -> PairDistance:
        """Signed distances (and gradients) of pairs `pair_ids` (default every pair) at q."""
        ids = np.arange(self.n_pairs) if pair_ids is None else np.asarray(pair_ids, int)
        m, d, gm, gd = self.model, self.data, self.geometry_model, self.geometry_data
        if gradient:
            pin.computeJointJacobians(m, d, q)
        else:
            pin.forwardKinematics(m, d, q)
        pin.updateGeometryPlacements(m, d, gm, gd)
        dist = np.empty(len(ids))
        p1, p2 = np.empty((len(ids), 3)), np.empty((len(ids), 3))
        grad = np.zeros((len(ids), m.nv)) if gradient else None
        for i, k in enumerate(ids):
            dist[i], p1[i], p2[i], n = self._exact(int(k))
            if gradient:
                a, b = self.pairs[k]
                grad[i] = n @ (self._point_jacobian(self.joint[b], p2[i]) - self._point_jacobian(self.joint[a], p1[i]))
        return PairDistance(dist, grad, p1, p2)

    def row_distances(self, q: np.ndarray, pairs: np.ndarray, gradient: bool) -> tuple[np.ndarray, np.ndarray | None]:
        """Distance of pair `pairs[r]` at configuration q[r] for every row r (rows with the same
        configuration next to each other share one kinematics pass): d [R], gradient [R, nv]."""
        m, d, gm, gd = self.model, self.data, self.geometry_model, self.geometry_data
        dist = np.empty(len(pairs))
        grad = np.zeros((len(pairs), m.nv)) if gradient else None
        # a new configuration where a row's differs from the previous row's (one vectorised test)
        new = np.r_[True, np.any(q[1:] != q[:-1], axis=1)] if len(q) else np.zeros(0, bool)
        for r, k in enumerate(pairs):
            if new[r]:
                (pin.computeJointJacobians if gradient else pin.forwardKinematics)(m, d, q[r])
                pin.updateGeometryPlacements(m, d, gm, gd)
            a, b = self.pairs[k]
            dist[r], p1, p2, normal = self._exact(int(k))
            if gradient:
                n = normal
                grad[r] = n @ (self._point_jacobian(self.joint[b], p2) - self._point_jacobian(self.joint[a], p1))
        return dist, grad

    def clearance(self, d_min: float) -> np.ndarray:
        """[P] the least distance to keep per pair: d_min, or half the pair's distance at the
        rest posture where that is smaller (a pair built closer than d_min, e.g. two wrist links,
        keeps half its own gap)."""
        return np.minimum(d_min, 0.5 * np.maximum(self.rest_distance, 0.0))

    def separate(self, q: np.ndarray, d_min: float, lo: np.ndarray, hi: np.ndarray, iterations: int = 40) -> np.ndarray:
        """The posture nearest q (least-norm steps) with every pair at least its clearance (plus
        1 mm) apart, within [lo, hi]: for start and end postures taken from a clip, whose hands a
        human rests on the thighs where the robot's hands would sit inside them."""
        target = self.clearance(d_min) + 1e-3
        q = np.clip(np.asarray(q, float).copy(), lo, hi)
        for _ in range(iterations):
            d = self.distances(q).distance
            bad = np.flatnonzero(d < target - 1e-4)
            if not len(bad):
                break
            res = self.distances(q, bad, gradient=True)
            G = res.gradient
            dq = G.T @ np.linalg.solve(G @ G.T + 1e-6 * np.eye(len(bad)), target[bad] - res.distance)
            q = np.clip(q + np.clip(dq, -0.1, 0.1), lo, hi)
        return q

    def row_bounds(self, q: np.ndarray, pairs: np.ndarray) -> np.ndarray:
        """[R] bounding-sphere lower bound of pair pairs[r]'s distance at q[r] (batched)."""
        R, p = joint_placements(self.model, q)
        rows = np.arange(len(q))
        out = 0.0
        for side in (0, 1):
            g = self.pairs[pairs, side]
            j = self.joint[g]
            c = p[rows, j] + np.einsum("rij,rj->ri", R[rows, j], self.sphere_center[g])
            out = c if side == 0 else np.linalg.norm(out - c, axis=1)
        return out - self.sphere_radius[self.pairs[pairs, 0]] - self.sphere_radius[self.pairs[pairs, 1]]

    def _exact(self, k: int, points: bool = True) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
        """Pair k at the placements in geometry_data: signed distance and (if `points`) witness
        points and unit normal from body 1 to body 2. Where EPA gives up (coal answers -DBL_MAX on
        some deep penetrations) the bounding spheres' signed distance and centres stand in.
        (Plain floats where it matters: this runs tens of thousands of times a check.)"""
        gm, gd = self.geometry_model, self.geometry_data
        res = pin.computeDistance(gm, gd, k)
        d = res.min_distance
        if -10.0 < d < 10.0:
            if not points:
                return d, None, None, None
            p1, p2, n = res.getNearestPoint1(), res.getNearestPoint2(), res.normal
            nn = float(n @ n)
            return d, p1, p2, (n / math.sqrt(nn) if nn > 1e-18 else _unit_normal(None, p1, p2))
        a, b = self.pairs[k]
        p1, p2 = gd.oMg[int(a)].act(self.sphere_local[a]), gd.oMg[int(b)].act(self.sphere_local[b])
        d = np.linalg.norm(p2 - p1) - self.sphere_radius[a] - self.sphere_radius[b]
        return float(d), p1, p2, _unit_normal(None, p1, p2)

    def screen(self, q: np.ndarray, below: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(row, pair, distance) of every row of q [T, nq] and pair closer than `below` (spheres
        first, exact distances where they do not clear it)."""
        if self.n_pairs == 0 or len(q) == 0:
            return np.zeros(0, int), np.zeros(0, int), np.zeros(0)
        rows, pairs = np.nonzero(self.sphere_bounds(q) < below)
        d, _ = self.row_distances(q[rows], pairs, gradient=False)
        keep = d < below
        return rows[keep], pairs[keep], d[keep]

    def _point_jacobian(self, joint: int, point: np.ndarray) -> np.ndarray:
        """[3, nv] velocity of a point fixed to `joint` (after computeJointJacobians)."""
        if joint == 0:
            return np.zeros((3, self.model.nv))
        J = pin.getJointJacobian(self.model, self.data, int(joint), pin.LOCAL_WORLD_ALIGNED)
        r = point - self.data.oMi[int(joint)].translation
        return J[:3] - pin.skew(r) @ J[3:]

    # --- many configurations ----------------------------------------------------------------
    def sphere_bounds(self, q: np.ndarray, chunk: int = 2000) -> np.ndarray:
        """[T, P] lower bounds of each pair's distance at each row of q [T, nq] (bounding spheres)."""
        R, p = joint_placements(self.model, q)
        a, b = self.pairs[:, 0], self.pairs[:, 1]
        radii = self.sphere_radius[a] + self.sphere_radius[b]
        out = np.empty((len(q), self.n_pairs))
        for s in range(0, len(q), chunk):
            c = p[s : s + chunk, self.joint] + np.einsum(
                "tgij,gj->tgi", R[s : s + chunk, self.joint], self.sphere_center
            )
            axes = [np.ascontiguousarray(c[:, :, i].T) for i in range(3)]  # [G, t]: row gathers are copies
            out[s : s + chunk] = np.sqrt(sum((x[a] - x[b]) ** 2 for x in axes)).T - radii
        return out

    def check(self, q: np.ndarray, tol: float = 2e-3, window: int = 16) -> SelfCheck:
        """Least signed distance over the rows of q [T, nq] (a motion sampled densely) and every
        pair, within `tol`, and the share of rows with a penetration (exact).

        Exact distances are computed only where two lower bounds allow a value below the running
        minimum (less `tol`) or below 0: the bounding spheres at each row, and the distance at two
        rows less how far the pair can have moved in between (each joint's change times the
        longest lever it has on the geometry). Windows of `window` rows are visited by increasing
        sphere bound and bisected until the bound clears them."""
        if self.n_pairs == 0 or len(q) == 0:
            return SelfCheck(float("inf"), "", -1, 0.0, 0, np.zeros((0, 2), int))
        walk = _Walk(self, q, tol)
        edges = np.unique(np.r_[np.arange(0, len(q), window), len(q) - 1])
        lb = self.sphere_bounds(q[edges])  # spheres at the window edges, widened by the travel between
        if len(edges) == 1:
            lbw, spans = lb, [(0, 0)]
        else:
            spans = list(zip(edges[:-1], edges[1:], strict=True))
            moved = walk.travel(edges[1:]) - walk.travel(edges[:-1])
            lbw = 0.5 * (lb[:-1] + lb[1:] - moved)
        order = np.argsort(lbw, axis=None)
        for w, k in zip(*np.unravel_index(order, lbw.shape), strict=True):
            if lbw[w, k] >= walk.threshold():
                break
            walk.interval(int(k), int(spans[w][0]), int(spans[w][1]))
        t, k = walk.where
        return SelfCheck(
            float(walk.best),
            self.pair_names[k] if k >= 0 else "",
            int(t),
            float(walk.colliding.mean()),
            walk.calls,
            np.array([key for key, v in walk.exact.items() if v < 0], dtype=int).reshape(-1, 2),
        )

    def levers(self) -> np.ndarray:
        """[nv, G]: an upper bound of how far geometry g's points can be from joint j's axis (the
        joint-to-joint offsets down the chain, the sphere's centre offset and its radius); 0 where
        j does not move g."""
        m = self.model
        W = np.zeros((m.nv, self.geometry_model.ngeoms))
        for g, j0 in enumerate(self.joint):
            reach = np.linalg.norm(self.sphere_center[g]) + self.sphere_radius[g]
            j = int(j0)
            while j > 0:
                W[m.joints[j].idx_v, g] = reach
                reach += np.linalg.norm(m.jointPlacements[j].translation)
                j = int(m.parents[j])
        return W


class _Walk:
    """The exact evaluations of SelfCollision.check: a cache, the running minimum, the bounds."""

    def __init__(self, sc: SelfCollision, q: np.ndarray, tol: float):
        self.sc, self.q, self.tol = sc, q, tol
        step = np.abs(np.diff(q, axis=0)) @ sc.levers()  # [T-1, G] largest displacement per row
        self.cum = np.vstack([np.zeros(step.shape[1]), np.cumsum(step, axis=0)])  # [T, G]
        self.exact: dict[tuple[int, int], float] = {}
        self.colliding = np.zeros(len(q), bool)
        self.best, self.where, self.calls = np.inf, (-1, -1), 0
        self.row = -1

    def travel(self, rows, k: int | None = None):
        """How far pair k (every pair if None) can have moved from row 0 to `rows` (cumulative)."""
        if k is None:
            c = self.cum[rows]
            return c[:, self.sc.pairs[:, 0]] + c[:, self.sc.pairs[:, 1]]
        a, b = self.sc.pairs[k]
        return self.cum[rows, a] + self.cum[rows, b]

    def threshold(self) -> float:
        """Below this a bound leaves something to find: a smaller minimum or a penetration."""
        return max(self.best - self.tol, 0.0)

    def distance(self, t: int, k: int) -> float:
        key = (t, k)
        if key not in self.exact:
            sc = self.sc
            if t != self.row:  # the placements of row t (one pair at a time: only as needed)
                pin.forwardKinematics(sc.model, sc.data, self.q[t])
                pin.updateGeometryPlacements(sc.model, sc.data, sc.geometry_model, sc.geometry_data)
                self.row = t
            v = sc._exact(k, points=False)[0]
            self.exact[key] = v
            self.calls += 1
            if v < 0:
                self.colliding[t] = True
            if v < self.best:
                self.best, self.where = v, key
        return self.exact[key]

    def interval(self, k: int, i0: int, i1: int) -> None:
        """Rows i0..i1 of pair k: bisected until the travel bound clears every part."""
        cum, (ga, gb) = self.cum, self.sc.pairs[k]
        stack = [(i0, i1)]
        while stack:
            a, b = stack.pop()
            da, db = self.distance(a, k), self.distance(b, k)
            if b - a <= 1:
                continue
            moved = cum[b, ga] + cum[b, gb] - cum[a, ga] - cum[a, gb]
            lower = 0.5 * (da + db - moved)
            if 0.5 * (da + db + moved) < 0:  # an upper bound: every row in between penetrates
                self.colliding[a : b + 1] = True
            need_sign = lower < 0 and not self.colliding[a + 1 : b].all()
            if not need_sign and lower >= self.best - self.tol:
                continue
            mid = (a + b) // 2
            stack += [(a, mid), (mid, b)]


_AXES = {"JointModelRX": 0, "JointModelRY": 1, "JointModelRZ": 2}


def joint_placements(model: pin.Model, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every joint's placement in the base frame for every row of q [T, nq]: R [T, njoints, 3, 3],
    p [T, njoints, 3] (joint 0 = the base). Batched over the rows (numpy) for chains of revolute
    RX/RY/RZ joints, a pinocchio loop otherwise."""
    n = len(q)
    R = np.empty((n, model.njoints, 3, 3))
    p = np.empty((n, model.njoints, 3))
    R[:, 0], p[:, 0] = np.eye(3), 0.0
    kinds = [model.joints[j].shortname() for j in range(1, model.njoints)]
    if any(k not in _AXES for k in kinds):
        data = model.createData()
        for i, qi in enumerate(q):
            pin.forwardKinematics(model, data, qi)
            for j in range(1, model.njoints):
                R[i, j], p[i, j] = data.oMi[j].rotation, data.oMi[j].translation
        return R, p
    for j in range(1, model.njoints):
        par, M = int(model.parents[j]), model.jointPlacements[j]
        a = _AXES[kinds[j - 1]]
        qi = q[:, model.joints[j].idx_q]
        c, s = np.cos(qi)[:, None], np.sin(qi)[:, None]
        base = R[:, par] @ M.rotation  # then the rotation about axis a mixes the other two columns
        u, w = (a + 1) % 3, (a + 2) % 3
        R[:, j, :, a] = base[:, :, a]
        R[:, j, :, u] = c * base[:, :, u] + s * base[:, :, w]
        R[:, j, :, w] = c * base[:, :, w] - s * base[:, :, u]
        p[:, j] = p[:, par] + R[:, par] @ M.translation
    return R, p


def _unit_normal(res, p1: np.ndarray, p2: np.ndarray) -> np.ndarray:
    """The unit normal from body 1 to body 2 (coal's, or the witness direction if it has none)."""
    n = np.asarray(res.normal, float) if res is not None else np.zeros(3)
    norm = np.linalg.norm(n)
    if norm > 1e-9 and np.isfinite(norm):
        return n / norm
    diff = p2 - p1
    return diff / max(np.linalg.norm(diff), 1e-12)


def _bounding_spheres(gm: pin.GeometryModel) -> tuple[np.ndarray, np.ndarray]:
    """A sphere around each geometry, in its parent joint's frame: centre [G, 3], radius [G]."""
    centers, radii = np.empty((gm.ngeoms, 3)), np.empty(gm.ngeoms)
    for i, go in enumerate(gm.geometryObjects):
        geom = go.geometry
        geom.computeLocalAABB()
        local = np.asarray(geom.aabb_center, float)
        centers[i] = go.placement.act(local)
        radii[i] = float(geom.aabb_radius)
    return centers, radii


# --- building it from a robot ---------------------------------------------------------------
_MODELS: dict[tuple, SelfCollision] = {}


def for_robot(robot: Robot) -> SelfCollision | None:
    """The robot's self-collision model (built once per robot and process); None for a robot
    with no URDF (a stand-in built in code)."""
    if getattr(robot, "urdf_path", None) is None:
        return None
    key = (robot.name, str(robot.urdf_path), id(robot))
    if key not in _MODELS:
        _MODELS[key] = _build(robot)
    return _MODELS[key]


def _build(robot: Robot) -> SelfCollision:
    fixed = pin.buildModelFromUrdf(str(robot.urdf_path))
    dirs = [str(p) for p in robot.spec.model.package_dirs]
    try:
        geom = pin.buildGeomFromUrdf(fixed, str(robot.urdf_path), pin.COLLISION, package_dirs=dirs)
    except (RuntimeError, ValueError) as exc:
        raise BadInput(f"pinocchio cannot read the URDF's collision geometry: {exc}", robot.urdf_path) from exc
    groups = _rigid_groups(robot, fixed)
    body = [groups[fixed.frames[g.parentFrame].name] for g in geom.geometryObjects]
    _convexify(geom)
    q = pin.neutral(fixed)
    values = {**robot.locked_q, **_standing(robot)}
    for j in list(fixed.names)[1:]:
        q[fixed.joints[fixed.getJointId(j)].idx_q] = values.get(j, 0.0)
    upper = set(robot.upper_joint_names)
    lock = [j for j in range(1, fixed.njoints) if fixed.names[j] not in upper]
    model, reduced = pin.buildReducedModel(fixed, geom, lock, q)
    if tuple(model.names[1:]) != tuple(robot.upper_joint_names):
        raise ValueError("the collision model's joints differ from the upper-body model's")
    allowed = mujoco_pairs(robot)
    return SelfCollision(model, reduced, body, allowed, robot.upper_rest_q)


def _standing(robot: Robot) -> dict[str, float]:
    full = robot.full_model
    q = robot.standing_q
    return {j: float(q[full.joints[full.getJointId(j)].idx_q]) for j in robot.joint_names}


def _convexify(geom: pin.GeometryModel) -> None:
    """Meshes -> their convex hulls (signed distance by GJK/EPA, as MuJoCo's mesh collisions)."""
    for go in geom.geometryObjects:
        g = go.geometry
        if hasattr(g, "buildConvexHull"):
            g.buildConvexHull(False, "Qt")
            go.geometry = g.convex


def _rigid_groups(robot: Robot, fixed: pin.Model) -> dict[str, str]:
    """URDF link -> its rigid group's name: the child link of the first non-locked joint up the
    tree (the pelvis for links welded to it), as MuJoCo names the body that carries the geoms."""
    root = ET.parse(robot.urdf_path).getroot()
    child = {j.get("name"): j.find("child").get("link") for j in root.findall("joint")}
    locked = set(robot.locked_q)
    out = {}
    for f in fixed.frames:
        if f.type != pin.FrameType.BODY:
            continue
        j = int(f.parentJoint)
        while j > 0 and fixed.names[j] in locked:
            j = int(fixed.parents[j])
        out[f.name] = robot.pelvis if j == 0 else child[fixed.names[j]]
    return out


def mujoco_pairs(robot: Robot) -> set[tuple[str, str]]:
    """Body-name pairs MuJoCo lets collide (sorted names): bodies with robot geoms, every pair not
    excluded (mjcf's adjacent, touching-at-standing and listed exclusions) and passing the
    contype/conaffinity filter."""
    import mujoco  # noqa: F401 - the model comes compiled from robot.mj_model()

    model = robot.mj_model()
    lay = robot.mj
    geoms = sorted(lay.robot_geom_ids)
    pairs = set()
    for i, g1 in enumerate(geoms):
        for g2 in geoms[i + 1 :]:
            b1, b2 = int(model.geom_bodyid[g1]), int(model.geom_bodyid[g2])
            if b1 == b2 or (min(b1, b2), max(b1, b2)) in lay.adjacent_body_pairs:
                continue
            if not (
                model.geom_contype[g1] & model.geom_conaffinity[g2]
                or model.geom_contype[g2] & model.geom_conaffinity[g1]
            ):
                continue
            pairs.add(tuple(sorted((model.body(b1).name, model.body(b2).name))))
    return pairs


# --- the replay's judge: MuJoCo's contacts ----------------------------------------------------
DEEP_CONTACT_M = 1e-3  # a robot-robot contact deeper than this counts as a collision in the tables


def replay_self_contact(
    model, qpos: np.ndarray, found: np.ndarray, dist: np.ndarray, floor_geom: str, max_steps: int = 200
) -> dict:
    """Robot-robot contact figures of a MuJoCo replay: steps with a contact, steps with one deeper
    than DEEP_CONTACT_M, the deepest penetration (m, >= 0) and the body pairs involved (from the
    contacts found again at up to `max_steps` of the contact steps, the deepest first)."""
    import mujoco

    steps = np.asarray(found) > 0
    pen = np.where(steps, -np.asarray(dist, float), 0.0).clip(min=0.0)
    pairs: dict[str, float] = {}
    rows = np.flatnonzero(steps)
    if len(rows):
        rows = rows[np.argsort(-pen[rows], kind="stable")][:max_steps]
        data = mujoco.MjData(model)
        floor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, floor_geom)
        deepest: dict[tuple[int, int], float] = {}
        for t in rows:
            data.qpos[:] = qpos[t]
            mujoco.mj_kinematics(model, data)
            mujoco.mj_collision(model, data)
            con = data.contact  # the arrays of all contacts at once (one Python object a contact was slow)
            g, d = con.geom.reshape(-1, 2), con.dist.reshape(-1)
            robot = (g[:, 0] != floor) & (g[:, 1] != floor)
            b = np.sort(model.geom_bodyid[g[robot]], axis=1)
            for (b1, b2), depth in zip(b.tolist(), (-d[robot]).tolist(), strict=True):
                deepest[b1, b2] = max(deepest.get((b1, b2), -np.inf), depth)
        for (b1, b2), depth in deepest.items():
            key = "|".join(sorted((model.body(b1).name, model.body(b2).name)))
            pairs[key] = max(pairs.get(key, 0.0), depth)
    listed = sorted(pairs, key=lambda k: -pairs[k])
    return {
        "self_contact_steps": int(steps.sum()),
        "self_contact_steps_over_1mm": int(np.count_nonzero(pen > DEEP_CONTACT_M)),
        "self_penetration_max_m": float(pen.max()) if len(pen) else 0.0,
        "self_contact_pairs": ";".join(listed),
    }
