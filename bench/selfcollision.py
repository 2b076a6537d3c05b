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

Distances: bounds first (vectorised over samples: bounding spheres, and bounding capsules fitted
to the hulls' vertices where the spheres come close; both below the hulls' distance), then coal's
GJK/EPA on the pairs the bounds cannot clear. Between configurations a distance changes by at most
each joint's change times its lever on the pair (`pair_levers`: the joints both bodies hang from
move them together and are left out), which lets a dense check (`check`: conservative advancement)
and a separation's rounds (`DistanceBounds`) skip most exact calls. Gradient of d = n . (p2 - p1) (n the unit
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
        self.capsule_a, self.capsule_b, self.capsule_radius = _bounding_capsules(
            gm, self.sphere_center, self.sphere_radius
        )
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
        """[R] lower bound of pair pairs[r]'s distance at q[r] (batched): the larger of the
        bounding spheres' and the bounding capsules' distances."""
        R, p = joint_placements(self.model, q)
        rows = np.arange(len(q))
        ends, centres = [], []
        for side in (0, 1):
            g = self.pairs[pairs, side]
            j = self.joint[g]
            for local, out in ((self.capsule_a, ends), (self.capsule_b, ends), (self.sphere_center, centres)):
                out.append(p[rows, j] + np.einsum("rij,rj->ri", R[rows, j], local[g]))
        a, b = self.pairs[pairs, 0], self.pairs[pairs, 1]
        cap = segment_distance(*ends) - self.capsule_radius[a] - self.capsule_radius[b]
        sph = np.linalg.norm(centres[0] - centres[1], axis=1) - self.sphere_radius[a] - self.sphere_radius[b]
        return np.maximum(cap, sph)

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
        rows, pairs = np.nonzero(self.lower_bounds(q) < below)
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
    def lower_bounds(self, q: np.ndarray, chunk: int = 500, capsules_below: float = 0.1) -> np.ndarray:
        """[T, P] lower bounds of each pair's distance at each row of q [T, nq]: the bounding
        spheres' distance, and where that is under `capsules_below` the larger of it and the
        bounding capsules' (`_bounding_capsules`; the spheres are cheap, the capsules tight)."""
        R, p = joint_placements(self.model, q)
        a, b = self.pairs[:, 0], self.pairs[:, 1]
        out = np.empty((len(q), self.n_pairs))
        for s in range(0, len(q), chunk):
            Rs, ps = R[s : s + chunk, self.joint], p[s : s + chunk, self.joint]

            def world(local, Rs=Rs, ps=ps):  # [3, G, t]: per axis, geometry-major (row gathers are copies)
                return (ps + np.einsum("tgij,gj->tgi", Rs, local)).transpose(2, 1, 0)

            c = world(self.sphere_center)
            sph = np.sqrt(sum((x[a] - x[b]) ** 2 for x in c)) - (self.sphere_radius[a] + self.sphere_radius[b])[:, None]
            k, t = np.nonzero(sph < capsules_below)
            e0, e1 = world(self.capsule_a), world(self.capsule_b)
            ga, gb = a[k], b[k]
            cap = _segment_distance_axes(e0[:, ga, t], e1[:, ga, t], e0[:, gb, t], e1[:, gb, t])
            sph[k, t] = np.maximum(sph[k, t], cap - self.capsule_radius[ga] - self.capsule_radius[gb])
            out[s : s + chunk] = sph.T
        return out

    def check(self, q: np.ndarray, tol: float = 2e-3, window: int = 16) -> SelfCheck:
        """Least signed distance over the rows of q [T, nq] (a motion sampled densely) and every
        pair, within `tol`, and the share of rows with a penetration (exact). `tol=inf`: the sign
        only (is any pair closer than 0, and where); the least distance is then that of the
        evaluated rows, an upper bound where no pair penetrates.

        Exact distances are computed only where two lower bounds allow a value below the running
        minimum (less `tol`) or below 0: the bounding spheres at the edges of windows of `window`
        rows, less how far the pair can move in between (`pair_levers`: each joint's change times
        its longest lever on the two bodies, the joints both hang from left out); then, pair by
        pair (the closest first) and forward in time through the windows the spheres do not
        clear, conservative advancement: from an exact distance d at row t, every later row the
        pair cannot have travelled |d| from (nor below the minimum less tol) is decided without
        a distance call: clear, or penetrating, with d's sign."""
        if self.n_pairs == 0 or len(q) == 0:
            return SelfCheck(float("inf"), "", -1, 0.0, 0, np.zeros((0, 2), int))
        walk = _Walk(self, q, tol)
        edges = np.unique(np.r_[np.arange(0, len(q), window), len(q) - 1])
        lb = self.lower_bounds(q[edges])  # spheres at the window edges, widened by the travel between
        if len(edges) == 1:
            lbw, spans = lb, np.array([[0, 0]])
        else:
            spans = np.stack([edges[:-1], edges[1:]], axis=1)
            lbw = 0.5 * (lb[:-1] + lb[1:] - (walk.cum[edges[1:]] - walk.cum[edges[:-1]]) @ walk.levers.T)
        low = lbw.min(axis=0)
        for k in np.argsort(low):
            if low[k] >= walk.threshold():
                break
            walk.pair(int(k), lbw[:, k], spans)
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

    def pair_levers(self) -> np.ndarray:
        """[P, nv]: how far pair k's distance can change per radian of joint j (an upper bound):
        the two bodies' levers, without the joints both hang from (turning one moves the two
        together, their distance stays: only the joints between them change it)."""
        if not hasattr(self, "_pair_levers"):
            W = self.levers()
            a, b = self.pairs[:, 0], self.pairs[:, 1]
            common = (W[:, a] > 0) & (W[:, b] > 0)
            self._pair_levers = np.where(common, 0.0, W[:, a] + W[:, b]).T.copy()
        return self._pair_levers


class _Walk:
    """The exact evaluations of SelfCollision.check: a cache, the running minimum, the bounds."""

    def __init__(self, sc: SelfCollision, q: np.ndarray, tol: float):
        self.sc, self.q, self.tol = sc, q, tol
        self.levers = sc.pair_levers()  # [P, nv]
        # cum[t, j]: the path length of joint j up to row t; a pair's travel = cum difference @ levers
        self.cum = np.vstack([np.zeros(q.shape[1]), np.cumsum(np.abs(np.diff(q, axis=0)), axis=0)])
        self.exact: dict[tuple[int, int], float] = {}
        self.colliding = np.zeros(len(q), bool)
        self.best, self.where, self.calls = np.inf, (-1, -1), 0
        self.row = -1

    def threshold(self) -> float:
        """Below this a bound leaves something to find: a smaller minimum or a penetration."""
        return 0.0 if self.tol == np.inf else max(self.best - self.tol, 0.0)  # (inf - inf: the sign only)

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

    def pair(self, k: int, lbw: np.ndarray, spans: np.ndarray) -> None:
        """Pair k through the windows whose bound `lbw` [W] leaves something to find (at the
        threshold of now: it only falls, so this visits at least what is needed), in time order;
        runs of such windows are advanced through as one."""
        travel = self.cum @ self.levers[k]  # [T] non-decreasing: the pair's path length
        flag = np.r_[False, lbw < self.threshold(), False]
        starts = np.flatnonzero(flag[1:] & ~flag[:-1])
        ends = np.flatnonzero(flag[:-1] & ~flag[1:]) - 1
        for w, e in zip(starts.tolist(), ends.tolist(), strict=True):
            self._advance(k, travel, int(spans[w, 0]), int(spans[e, 1]))

    def _advance(self, k: int, travel: np.ndarray, t: int, end: int) -> None:
        """Rows t..end of pair k by conservative advancement (see SelfCollision.check)."""
        while t <= end:
            d = self.distance(t, k)
            margin = min(abs(d), d - (self.best - self.tol))  # inf - inf cannot occur: best <= d
            nxt = max(t + 1, int(np.searchsorted(travel, travel[t] + margin, side="right")))
            if d < 0:
                self.colliding[t + 1 : min(nxt, end + 1)] = True  # no row in reach gets back to 0
            t = nxt


class DistanceBounds:
    """Lower bounds of every pair's distance at N configurations that move a little at a time
    (a separation's iterations): the bounding spheres, or the exact distance where it was
    computed less how far the pair can have moved since (`pair_levers`), whichever is larger.
    A configuration that hardly moved keeps its exact distances as bounds: only the pairs near
    the threshold are computed again."""

    def __init__(self, col: SelfCollision, q: np.ndarray):
        self.col = col
        self.q = np.array(q, float)
        self.lower = col.lower_bounds(self.q)  # [N, P]
        self.known = np.zeros(self.lower.shape, bool)  # lower is the exact distance at q
        self.calls = 0

    def move(self, rows: np.ndarray, q: np.ndarray) -> None:
        """Configurations `rows` are now q [len(rows), nq]."""
        rows = np.asarray(rows, int)
        if not len(rows):
            return
        change = np.abs(q - self.q[rows])
        moved = change.max(axis=1) > 0
        rows, q, change = rows[moved], q[moved], change[moved]
        self.lower[rows] = np.maximum(self.lower[rows] - change @ self.col.pair_levers().T, self.col.lower_bounds(q))
        self.known[rows] = False
        self.q[rows] = q

    def below(self, rows: np.ndarray, below: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(row, pair, distance) of every pair of configurations `rows` closer than `below` (exact)."""
        sub = self.lower[rows]
        r, k = np.nonzero(sub < below)
        todo = ~self.known[rows[r], k]
        d = sub[r, k]
        if todo.any():
            d[todo], _ = self.col.row_distances(self.q[rows[r[todo]]], k[todo], gradient=False)
            self.calls += int(todo.sum())
            self.lower[rows[r[todo]], k[todo]] = d[todo]
            self.known[rows[r[todo]], k[todo]] = True
        keep = d < below
        return rows[r[keep]], k[keep], d[keep]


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


def segment_distance(a0: np.ndarray, a1: np.ndarray, b0: np.ndarray, b1: np.ndarray) -> np.ndarray:
    """Distance between segments [a0, a1] and [b0, b1] (arrays [..., 3], batched): the clamped
    closest points (Ericson, Real-Time Collision Detection, 5.1.9), zero-length segments too."""
    return _segment_distance_axes(*(np.moveaxis(x, -1, 0) for x in (a0, a1, b0, b1)))


def _segment_distance_axes(a0, a1, b0, b1) -> np.ndarray:
    """segment_distance on arrays [3, ...] (axis first: three plain products, no einsum)."""

    def dot(x, y):
        return x[0] * y[0] + x[1] * y[1] + x[2] * y[2]

    d1, d2, r = a1 - a0, b1 - b0, a0 - b0
    a, e, b, c, f = dot(d1, d1), dot(d2, d2), dot(d1, d2), dot(d1, r), dot(d2, r)
    eps = 1e-12
    a_ok, e_ok = a > eps, e > eps
    a_safe, e_safe = np.where(a_ok, a, 1.0), np.where(e_ok, e, 1.0)
    denom = a * e - b * b
    ok = denom > eps * np.maximum(a * e, eps)
    s = np.where(ok, np.clip((b * f - c * e) / np.where(ok, denom, 1.0), 0.0, 1.0), 0.0)
    t = (b * s + f) / e_safe
    s = np.where(t < 0, np.clip(-c / a_safe, 0.0, 1.0), np.where(t > 1, np.clip((b - c) / a_safe, 0.0, 1.0), s))
    s = np.where(a_ok, np.where(e_ok, s, np.clip(-c / a_safe, 0.0, 1.0)), 0.0)
    t = np.where(a_ok, np.clip(t, 0.0, 1.0), np.where(e_ok, np.clip(f / e_safe, 0.0, 1.0), 0.0))
    t = np.where(e_ok, t, 0.0)
    return np.sqrt(sum((r[i] + s * d1[i] - t * d2[i]) ** 2 for i in range(3)))


def _bounding_capsules(gm: pin.GeometryModel, centers: np.ndarray, radii: np.ndarray):
    """A capsule around each geometry, in its parent joint's frame: ends a, b [G, 3], radius [G].
    The axis is the principal axis of the points (hull vertices, a box's corners) that gives the
    least volume, the radius the largest distance of a point from it, the segment the shortest
    that keeps every point inside; a convex set whose vertices are inside lies inside, so its
    distance bounds the hull's from below. A geometry with no points, or where the capsule is
    no smaller than the bounding sphere, keeps the sphere (a capsule of length 0)."""
    A, B, rad = centers.copy(), centers.copy(), radii.copy()
    for i, go in enumerate(gm.geometryObjects):
        g = go.geometry
        if type(g).__name__ == "Sphere":  # the sphere itself (its AABB's is sqrt(3) x larger)
            A[i] = B[i] = go.placement.translation
            rad[i] = float(g.radius)
            continue
        pts = _points(g)
        if pts is None:
            continue
        inflate = float(g.getSweptSphereRadius()) if hasattr(g, "getSweptSphereRadius") else 0.0
        best = None
        c = pts.mean(axis=0)
        for u in np.linalg.svd(pts - c, full_matrices=False)[2]:
            t = (pts - c) @ u
            rho = np.linalg.norm((pts - c) - t[:, None] * u, axis=1)
            r = float(rho.max()) + 1e-6
            slack = np.sqrt(np.maximum(r * r - rho * rho, 0.0))
            lo, hi = float(np.max(t - slack)), float(np.min(t + slack))  # segment [lo_end, hi_end]
            t0, t1 = (hi, lo) if hi <= lo else ((lo + hi) / 2, (lo + hi) / 2)
            # (t0 <= t1: the segment; otherwise one point in between covers every point)
            vol = np.pi * r * r * max(t1 - t0, 0.0) + 4.0 / 3.0 * np.pi * r**3
            if best is None or vol < best[0]:
                best = (vol, c + t0 * u, c + t1 * u, r)
        vol, a, b, r = best
        r += inflate
        if vol >= 4.0 / 3.0 * np.pi * radii[i] ** 3 or r >= radii[i]:
            continue
        A[i], B[i], rad[i] = go.placement.act(a), go.placement.act(b), r
    return A, B, rad


def _points(geom) -> np.ndarray | None:
    """[n, 3] points whose convex hull holds the geometry (a hull's vertices, a box's corners, a
    cylinder's two end polygons drawn round its end circles), in its own frame; None where not known."""
    name = type(geom).__name__
    if hasattr(geom, "points") and name.startswith("Convex"):
        pts = np.asarray(geom.points(), float)
        return pts if len(pts) else None
    if name == "Box":
        h = np.asarray(geom.halfSide, float)
        return np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h
    if name == "Cylinder":
        # the capsule around a cylinder: axis z, radius r, the segment its two end discs' centres
        r, h = float(geom.radius), float(geom.halfLength)
        ang = np.linspace(0.0, 2 * np.pi, 64, endpoint=False)
        ring = np.stack([r * np.cos(ang), r * np.sin(ang), np.zeros_like(ang)], axis=1) / np.cos(np.pi / 64)
        return np.concatenate([ring + [0, 0, -h], ring + [0, 0, h]])
    return None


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
