"""The standing robot as one rigid-body system: the upper body's joints, the pelvis translated
(orientation kept upright) and the legs that keep both soles flat and fixed on the floor.

For a pelvis translation p(t) from its standing position (world axes) the legs follow by inverse
kinematics (`legs`): each foot's placement is a 6-D equality solved by Gauss-Newton on the leg's
six joints, then
    qd_legs  = K pd,          K = -J_leg^-1 J_base[:, :3] R^T    (the foot's velocity is zero)
    qdd_legs = J_leg^-1 (-J_base[:, :3] R^T pdd - Jdot v)         (and its acceleration)
with J the foot frame's LOCAL Jacobian and Jdot v its acceleration at zero joint acceleration.
Free-flyer inverse dynamics (pinocchio RNEA) of that state gives the wrench the floor must supply
(`floor_wrench`, world axes, about the world origin) and every joint's torque; the legs' torques
subtract the floor's push at the sole corners, split as flat soles can carry it (bench.footforce,
as the replay's leg feed-forward does). `ZmpRows` writes "ZMP inside the support polygon shrunk by
a margin" as rows linear in that wrench: the ZMP (-n_y, n_x) / f_z lies on the inner side of an
edge a . z <= b exactly when a . (-n_y, n_x) - b f_z <= 0 (f_z > 0).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import pinocchio as pin
from scipy.interpolate import BSpline

from bench import metrics as mt
from bench.balance import LegMotion
from bench.footforce import CornerForces, pyramid_edges
from bench.legkin import BatchFoot, pose_error
from bench.planzmp import WholeBody

IK_TOL = 1e-10  # foot pose error (m, rad) at which the leg inverse kinematics stops


class LegState(NamedTuple):
    q: np.ndarray  # [T, L] leg joints (robot.leg_joint_names order)
    qd: np.ndarray
    qdd: np.ndarray
    K: np.ndarray  # [T, L, 3] d q_legs / d pelvis translation (world axes)
    foot_error: np.ndarray  # [T] largest foot pose error left by the inverse kinematics (m or rad)
    foot_jacobians: tuple | None = None  # per foot [n_feet, T, 6, 6] LOCAL: the base's and the leg's columns
    feet: tuple = ()  # bench.legkin.FootKinematics of each foot at q


class LegSplit(NamedTuple):
    G: np.ndarray  # [T, L, 6] leg torques = tau_legs - G base rows (the floor's push at the corners)
    free: np.ndarray  # [T, K E] the split's positive pyramid-edge weights (its active set)


class ZmpRows(NamedTuple):
    """Edges a_e . z <= b_e of the support polygon shrunk by a margin: a [E, 2] unit outward
    normals, b [E] offsets (world, metres)."""

    a: np.ndarray
    b: np.ndarray

    def values(self, wrench: np.ndarray) -> np.ndarray:
        """a . (-n_y, n_x) - b f_z [T, E] for floor wrenches [T, 6] (force, moment at the origin):
        <= 0 where the ZMP lies inside (when f_z > 0), in N m."""
        z = np.stack([-wrench[:, 4], wrench[:, 3]], axis=1)
        return z @ self.a.T - wrench[:, 2:3] * self.b[None, :]

    def jacobian(self) -> np.ndarray:
        """d values / d wrench: [E, 6] (constant: the rows are linear in the wrench)."""
        out = np.zeros((len(self.b), 6))
        out[:, 2] = -self.b
        out[:, 3] = self.a[:, 1]
        out[:, 4] = -self.a[:, 0]
        return out


def shrunk_edges(hull: np.ndarray, margin_m: float) -> ZmpRows:
    """The half-planes of a counter-clockwise convex polygon [K >= 3, 2], each moved `margin_m`
    inwards."""
    d = np.roll(hull, -1, axis=0) - hull
    n = np.stack([d[:, 1], -d[:, 0]], axis=1) / np.linalg.norm(d, axis=1, keepdims=True)
    return ZmpRows(n, np.einsum("ij,ij->i", n, hull) - margin_m)


class StandingBody:
    """The free-flyer model with the feet fixed at their standing placements (see the module
    docstring): leg inverse kinematics, full states, floor wrench, leg torques."""

    def __init__(self, robot: Any):
        self.robot = robot
        self.wb = wb = WholeBody(robot)
        self.model, self.data = wb.model, wb.model.createData()
        self.R = wb.base0.rotation.copy()
        self.base0 = wb.base0.translation.copy()
        self.targets = wb.foot_placements()
        legs_v = list(wb.legs_v)
        self.foot_cols = [np.array([legs_v.index(c) for c in cols]) for cols in wb.foot_legs_v]
        self.hull = wb.support_hull()
        self.weight = float(pin.computeTotalMass(self.model) * np.linalg.norm(self.model.gravity.linear))
        self.com_height = wb.com_height()
        self.edges = pyramid_edges(0.8 * float(robot.spec.mujoco.friction[0]))
        self.corners = [np.asarray(s.corners, float) for s in robot.soles]
        self._legs_model()

    def _legs_model(self) -> None:
        """The free flyer and the legs only (the upper body locked): the feet's kinematics do
        not depend on it, and the inverse kinematics' calls cost half as much."""
        full, wb = self.model, self.wb
        upper = [full.getJointId(j) for j in self.robot.upper_joint_names]
        self.lm = lm = pin.buildReducedModel(full, upper, wb.q0)
        self.ld = lm.createData()
        if tuple(lm.names[2:]) != tuple(self.robot.leg_joint_names):
            raise ValueError("the legs' model does not keep the legs' order")
        self.feet = [BatchFoot(lm, lm.getFrameId(s.body)) for s in self.robot.soles]
        if any(not np.array_equal(f.idx_v - 6, c) for f, c in zip(self.feet, self.foot_cols, strict=True)):
            raise ValueError("the legs' model does not keep the legs' order")
        zero = np.zeros((1, 3))
        self.K0 = np.zeros((len(wb.legs_v), 3))
        self.K0 = self.legs(zero, zero, zero, tol=1e-12).K[0]  # the standing legs' K (first-order starts)

    def legs(
        self,
        offset: np.ndarray,
        vel: np.ndarray,
        acc: np.ndarray,
        q_init: np.ndarray | None = None,
        tol: float = IK_TOL,
    ) -> LegState:
        """Leg joints and their derivatives for pelvis translations offset, vel, acc [T, 3], all
        samples at once (bench.legkin). The inverse kinematics starts from q_init [T, L], else from
        the standing legs moved by the standing K."""
        wb = self.wb
        T, L = len(offset), len(wb.legs_v)
        Q = np.tile(np.r_[wb.q0[:7], wb.q0[wb.legs_q]], (T, 1))  # the legs' model's q
        Q[:, :3] += offset
        Q[:, 7:] += np.einsum("lc,tc->tl", self.K0, offset) if q_init is None else q_init - Q[:, 7:]
        fks, err = self._ik(Q, tol)
        far = np.flatnonzero(err > tol)
        if len(far):  # a far start: again from the standing legs, with more iterations
            Qf = Q[far]
            Qf[:, 7:] = wb.q0[wb.legs_q]
            fk_far, err[far] = self._ik(Qf, tol, iterations=20)
            Q[far] = Qf
            fks = [
                fk._replace(**{k: _put(getattr(fk, k), far, getattr(ff, k)) for k in fk._fields})
                for fk, ff in zip(fks, fk_far, strict=True)
            ]
        Jl = np.stack([fk.J[:, :, 6:] for fk in fks])
        Jb = np.stack([fk.J[:, :, :6] for fk in fks])
        K = np.empty((T, L, 3))
        qd, qdd = np.empty((T, L)), np.empty((T, L))
        for i, (foot, fk, pos) in enumerate(zip(self.feet, fks, self.foot_cols, strict=True)):
            K[:, pos] = -np.linalg.solve(Jl[i], Jb[i][:, :, :3] @ self.R.T)
            qd[:, pos] = np.einsum("tlc,tc->tl", K[:, pos], vel)
            rhs = -np.einsum("tij,tj->ti", Jb[i][:, :, :3] @ self.R.T, acc) - foot.drift(fk, qd[:, pos])
            qdd[:, pos] = np.linalg.solve(Jl[i], rhs[..., None])[..., 0]
        return LegState(Q[:, 7:], qd, qdd, K, err, (Jb, Jl), tuple(fks))

    def _ik(self, Q: np.ndarray, tol: float, iterations: int = 8) -> tuple[list, np.ndarray]:
        """Newton on both feet's 6-D placement errors, in place on the legs' model's Q [T, nq], all
        samples at once (those converged stay); the feet's kinematics at the final Q and the error
        left [T]."""
        active = np.arange(len(Q))
        fks = [foot.placement(Q, self.R) for foot in self.feet]
        errs = [pose_error(fk, t) for fk, t in zip(fks, self.targets, strict=True)]
        for _ in range(iterations):
            worst = np.max([np.abs(e).max(axis=1) for e in errs], axis=0)
            active = np.flatnonzero(worst >= tol)
            if not len(active):
                break
            for foot, fk, e in zip(self.feet, fks, errs, strict=True):
                step = np.linalg.solve(fk.J[active][:, :, 6:], e[active][..., None])[..., 0]
                Q[active[:, None], foot.idx_q[None, :]] += step
            sub = Q[active]
            for i, foot in enumerate(self.feet):
                fa = foot.placement(sub, self.R)
                fks[i] = fks[i]._replace(**{k: _put(getattr(fks[i], k), active, getattr(fa, k)) for k in fa._fields})
                errs[i][active] = pose_error(fa, self.targets[i])
        worst = np.max([np.abs(e).max(axis=1) for e in errs], axis=0)
        return fks, worst

    def qdd_from_drift(self, legs: LegState, qd: np.ndarray, acc: np.ndarray) -> np.ndarray:
        """The legs' accelerations [T, L] for leg speeds qd [T, L] and pelvis acceleration acc [T, 3]
        at the legs' positions (whose feet kinematics `legs` holds)."""
        Jb, Jl = legs.foot_jacobians
        qdd = np.empty_like(qd)
        for i, (foot, fk, pos) in enumerate(zip(self.feet, legs.feet, self.foot_cols, strict=True)):
            rhs = -np.einsum("tij,tj->ti", Jb[i][:, :, :3] @ self.R.T, acc) - foot.drift(fk, qd[:, pos])
            qdd[:, pos] = np.linalg.solve(Jl[i], rhs[..., None])[..., 0]
        return qdd

    def states(self, up: tuple, pelvis: tuple, legs: LegState) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Full-model q [T, nq], v, a [T, nv] from the upper body's (q, qd, qdd) [T, J], the
        pelvis translation's (p, pd, pdd) [T, 3] and the legs."""
        wb = self.wb
        T = len(up[0])
        Q = np.tile(wb.q0, (T, 1))
        V, A = np.zeros((T, self.model.nv)), np.zeros((T, self.model.nv))
        Q[:, :3] += pelvis[0]
        V[:, :3], A[:, :3] = pelvis[1] @ self.R, pelvis[2] @ self.R  # R^T x, row-wise
        Q[:, wb.upper_q], V[:, wb.upper_v], A[:, wb.upper_v] = up
        Q[:, wb.legs_q], V[:, wb.legs_v], A[:, wb.legs_v] = legs.q, legs.qd, legs.qdd
        return Q, V, A

    def inverse_dynamics(self, Q, V, A) -> tuple[np.ndarray, np.ndarray]:
        """RNEA rows tau [T, nv] (no contact: the base rows are what the floor must supply) and the
        floor wrench [T, 6] (force, moment about the world origin, world axes)."""
        m, d = self.model, self.data
        tau = np.empty((len(Q), m.nv))
        for k in range(len(Q)):
            tau[k] = pin.rnea(m, d, Q[k], V[k], A[k])
        return tau, self.floor_wrench(tau, Q)

    def floor_wrench(self, tau: np.ndarray, Q: np.ndarray) -> np.ndarray:
        f = tau[:, :3] @ self.R.T
        n = tau[:, 3:6] @ self.R.T + np.cross(Q[:, :3], f)
        return np.concatenate([f, n], axis=1)

    def leg_torques(self, tau: np.ndarray, legs: LegState) -> np.ndarray:
        """Leg joint torques [T, L]: the RNEA rows minus the floor's push at the sole corners
        (bench.footforce's split of the base rows: regularised least squares, batched, NNLS
        where a corner would pull). The corners' Jacobians come from the feet's LOCAL ones that
        `legs` kept (the feet fixed: their rotations are the standing ones)."""
        return self.leg_torques_warm(tau, legs)[0]

    def leg_torques_warm(self, tau: np.ndarray, legs: LegState, free: np.ndarray | None = None):
        """`leg_torques` and the split's positive edge weights [T, K E], its NNLS started from the
        set `free` (a previous solve's at nearby states: the same answer, the problem is strictly
        convex, in one or two active-set rounds instead of up to a dozen)."""
        gen, leg_rows = self._corner_jacobians(legs)
        fk, weights = self._corner_forces(gen, tau[:, :6], free)
        out = tau[:, self.wb.legs_v].copy()
        for k, (i, Jk) in enumerate(leg_rows):
            out[:, self.foot_cols[i]] -= np.einsum("til,ti->tl", Jk, fk[:, k])
        return out, weights > 0.0

    def leg_split(self, legs: LegState, base: np.ndarray, free: np.ndarray | None = None) -> LegSplit:
        """The linear map G [T, L, 6] with leg_torques = tau_legs - G base for the base rows `base`
        [T, 6] at these legs: on the set of pyramid-edge weights the split leaves positive (`free`
        [T, K E], found here unless given) the regularised NNLS is the least squares
        (A_S^T A_S + reg^2 I)^-1 A_S^T b, linear in b; the set is locally constant, so G is the
        leg torques' exact derivative by the base rows, and G at displaced legs (the same `free`)
        their derivative by the geometry."""
        gen, leg_rows = self._corner_jacobians(legs)
        A, scale, reg, E = self._split_matrix(gen)
        if free is None:
            free = self._corner_weights(A, base * scale, reg) > 0.0
        T = len(free)
        X = _free_set_operator(A, reg, free) * scale[None, None, :]  # weights per base row [T, K E, 6]
        F = np.einsum("tkec,ei->tkic", X.reshape(T, -1, len(E), 6), E)  # corner forces per base row
        G = np.zeros((T, len(self.wb.legs_v), 6))
        for k, (i, Jk) in enumerate(leg_rows):
            G[:, self.foot_cols[i]] += np.einsum("til,tic->tlc", Jk, F[:, k])
        return LegSplit(G, free)

    def _corner_jacobians(self, legs: LegState) -> tuple[np.ndarray, list]:
        """The corners' base columns [T, K, 3, 6] and, per corner, (foot, leg columns [T, 3, 6])."""
        Jb, Jl = legs.foot_jacobians
        gen, leg_rows = [], []
        for i, (foot, cs) in enumerate(zip(self.targets, self.corners, strict=True)):
            Rf = foot.rotation
            lin_b, ang_b = Rf @ Jb[i][:, :3], Rf @ Jb[i][:, 3:]  # LOCAL_WORLD_ALIGNED, [T, 3, 6]
            lin_l, ang_l = Rf @ Jl[i][:, :3], Rf @ Jl[i][:, 3:]
            for c in cs:
                S = pin.skew(Rf @ c)
                gen.append(lin_b - S @ ang_b)
                leg_rows.append((i, lin_l - S @ ang_l))
        return np.stack(gen, axis=1), leg_rows

    def _split_matrix(self, gen: np.ndarray):
        """bench.footforce.CornerForces' scaled A [T, 6, K E], scale [6], reg and edges."""
        probe = CornerForces(gen[0], self.edges)
        E, reg, scale = probe.edges, probe.reg, probe.scale
        T, K = gen.shape[:2]
        A = np.einsum("tkid,ei->tdke", gen, E).reshape(T, 6, K * len(E)) * scale[None, :, None]
        return A, scale, reg, E

    def _corner_weights(self, A: np.ndarray, b: np.ndarray, reg: float, free: np.ndarray | None = None) -> np.ndarray:
        """The split's edge weights [T, K E] (bench.footforce.CornerForces.solve, batched): the
        least squares where every weight comes out positive; elsewhere the regularised NNLS,
        found by a batched active set (`_active_set`, from `free` when given), NNLS itself where
        that does not settle."""
        if free is not None and free.shape == A.shape[::2]:
            return _active_set(A, b, reg, free.copy())
        x = _free_set_solution(A, b, reg, np.ones(A.shape[::2], bool))
        neg = np.flatnonzero(x.min(axis=1) < 0.0)
        if len(neg):
            x[neg] = _active_set(A[neg], b[neg], reg, x[neg] > 0.0)
        return x

    def _corner_forces(self, gen: np.ndarray, wrench: np.ndarray, free=None) -> tuple[np.ndarray, np.ndarray]:
        """bench.footforce.CornerForces.solve for one generator per sample [T, K, 3, 6]: the corner
        forces [T, K, 3] and the edge weights [T, K E]."""
        A, scale, reg, E = self._split_matrix(gen)
        x = self._corner_weights(A, wrench * scale, reg, free)
        return np.einsum("tke,ei->tki", x.reshape(len(gen), -1, len(E)), E), x

    def zmp(self, wrench: np.ndarray) -> np.ndarray:
        """[T, 2] ZMP of floor wrenches; NaN where the floor would not push."""
        z = mt.zmp_from_base_wrench(wrench[:, :3], wrench[:, 3:])
        z[wrench[:, 2] <= 0] = np.nan
        return z


def rest_zmp(body: StandingBody, q_upper: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """ZMP [n, 2] of the robot at rest in the upper-body posture q_upper [J] with the pelvis at
    `offsets` [n, 3] (the legs by inverse kinematics): at rest, the centre of mass's projection."""
    n = len(offsets)
    zero = np.zeros_like(offsets)
    up = (np.tile(q_upper, (n, 1)), np.zeros((n, len(q_upper))), np.zeros((n, len(q_upper))))
    Q, V, A = body.states(up, (offsets, zero, zero), body.legs(offsets, zero, zero))
    return body.zmp(body.inverse_dynamics(Q, V, A)[1])


def reachable_box(body: StandingBody, box_m: float, rise_m: float, tol: float = 1e-8) -> float:
    """The largest half-width <= box_m (in steps of 10 %) of the pelvis box |p_x|, |p_y| <= b,
    -b <= p_z <= rise_m whose every corner the legs reach with both feet in place. The reachable
    offsets are the intersection of the two hips' reach (balls about the ankles): convex, so
    the corners' reach holds for the whole box, where a solve's spline stays (its coefficients'
    bounds). A box too wide for a small robot (G1: 0.15 m) let a solve walk the pelvis out of
    the legs' reach, where its torques and ZMP describe no standing robot."""
    b = float(box_m)
    for _ in range(40):
        pts = np.array([(sx * b, sy * b, z) for sx in (-1, 1) for sy in (-1, 1) for z in (-b, rise_m)])
        zero = np.zeros_like(pts)
        if body.legs(pts, zero, zero).foot_error.max() <= tol:
            return b
        b *= 0.9
    return b


class RestBalance(NamedTuple):
    offset: np.ndarray  # [3] pelvis translation from standing (z = 0)
    margin_m: float  # the rest ZMP's signed distance to the soles' hull there (+ inside)


def balanced_rest(body: StandingBody, q_upper: np.ndarray, margin_m: float, box_m: float) -> RestBalance:
    """A horizontal pelvis offset that puts the rest ZMP of posture q_upper `margin_m` inside the
    soles' hull: none when it is already; else the ZMP moved straight toward the hull's centroid
    until that far inside (the margin is concave along the segment: bisection), reached by Newton
    steps on the offset (its 2 x 2 Jacobian by differences), |p_x|, |p_y| <= box_m. A rest posture
    that leans past the soles (a lean held at a clip's end) is held by shifting the hips back, as a
    person does, rather than refused."""
    from bench.planzmp import hull_margin

    p = np.zeros(3)
    z = rest_zmp(body, q_upper, p[None])[0]
    m0 = float(hull_margin(z[None], body.hull)[0])
    if m0 >= margin_m:
        return RestBalance(p, m0)
    c = body.hull.mean(axis=0)
    if float(hull_margin(c[None], body.hull)[0]) < margin_m:
        return RestBalance(p, m0)  # soles too small for that margin anywhere
    lo, hi = 0.0, 1.0
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if hull_margin((z + mid * (c - z))[None], body.hull)[0] >= margin_m else (mid, hi)
    target, eps = z + hi * (c - z), 1e-4
    for _ in range(6):
        zs = rest_zmp(body, q_upper, p[None] + np.array([[0, 0, 0], [eps, 0, 0], [0, eps, 0]]))
        err = target - zs[0]
        if np.abs(err).max() < 1e-6:
            break
        p[:2] = np.clip(p[:2] + np.linalg.solve((zs[1:] - zs[0]).T / eps, err), -box_m, box_m)
    z = rest_zmp(body, q_upper, p[None])[0]
    return RestBalance(p, float(hull_margin(z[None], body.hull)[0]))


def _put(full: np.ndarray, rows: np.ndarray, part: np.ndarray) -> np.ndarray:
    out = np.array(full, copy=True)
    out[rows] = part
    return out


def _free_set_operator(A: np.ndarray, reg: float, free: np.ndarray) -> np.ndarray:
    """X [T, n, 6] with X b = argmin |A x - b|^2 + reg^2 |x|^2, x = 0 off `free` [T, n]: the
    stacked least squares [A_S; reg I] by QR (the free columns may leave A_S rank-deficient, where
    the normal equations' squared condition number would cost digits)."""
    n = A.shape[2]
    M = np.concatenate([A * free[:, None, :], np.broadcast_to(reg * np.eye(n), (len(A), n, n))], axis=1)
    Qm, Rm = np.linalg.qr(M)
    return np.linalg.solve(Rm, Qm[:, :6, :].transpose(0, 2, 1))


def _free_set_solution(A: np.ndarray, b: np.ndarray, reg: float, free: np.ndarray) -> np.ndarray:
    """argmin |A x - b|^2 + reg^2 |x|^2 with x = 0 off `free` [T, n]: A_S^T (A_S A_S^T + reg^2 I)^-1 b
    (6 x 6 solves), or, where the free columns leave A_S (nearly) rank-deficient and those would
    lose digits to its squared condition number, `_free_set_operator`'s QR."""
    As = A * free[:, None, :]
    M = As @ As.transpose(0, 2, 1) + reg**2 * np.eye(A.shape[1])
    x = np.einsum("tdn,td->tn", As, np.linalg.solve(M, b[..., None])[..., 0])
    weak = np.flatnonzero(np.linalg.eigvalsh(M)[:, 0] < 1e3 * reg**2)
    if len(weak):
        x[weak] = np.einsum("tnd,td->tn", _free_set_operator(A[weak], reg, free[weak]), b[weak])
    return x


def _active_set(A: np.ndarray, b: np.ndarray, reg: float, free: np.ndarray, rounds: int = 12) -> np.ndarray:
    """The regularised NNLS min |A x - b|^2 + reg^2 |x|^2, x >= 0, of many samples at once: the
    free set's least squares, then drop the weights that come out negative and free those whose
    gradient A^T (A x - b) + reg^2 x is negative, until the KKT conditions hold (the problem is
    strictly convex: that point is NNLS's answer); scipy's NNLS for the samples left."""
    x = np.zeros(free.shape)
    todo = np.arange(len(b))
    for _ in range(rounds):
        xs = _free_set_solution(A[todo], b[todo], reg, free[todo])
        r = np.einsum("tdn,tn->td", A[todo], xs) - b[todo]
        g = np.einsum("tdn,td->tn", A[todo], r) + reg**2 * xs
        tol = 1e-10 * (1.0 + np.abs(b[todo]).max(axis=1, keepdims=True))
        bad_x, bad_g = free[todo] & (xs < 0.0), ~free[todo] & (g < -tol)
        done = ~(bad_x.any(axis=1) | bad_g.any(axis=1))
        x[todo[done]] = np.maximum(xs[done], 0.0)
        keep = ~done
        free[todo[keep]] = (free[todo[keep]] & ~bad_x[keep]) | bad_g[keep]
        todo = todo[keep]
        if not len(todo):
            return x
    for k in todo:
        x[k] = _nnls(A[k], b[k], reg)
    return x


def _nnls(A: np.ndarray, b: np.ndarray, reg: float) -> np.ndarray:
    """The regularised non-negative least squares of bench.footforce for one sample."""
    from scipy.optimize import nnls

    n = A.shape[1]
    x, _ = nnls(np.vstack([A, reg * np.eye(n)]), np.r_[b, np.zeros(n)], maxiter=50 * n)
    return x


def sample_pelvis(spline, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pelvis translation, velocity, acceleration [T, 3] of a BSpline of offsets; held (at rest)
    outside its interval."""
    times = np.asarray(times, float)
    t0, t1 = float(spline.t[spline.k]), float(spline.t[-spline.k - 1])
    inside = ((times >= t0) & (times <= t1))[:, None]
    t = np.clip(times, t0, t1)
    return spline(t), spline(t, 1) * inside, spline(t, 2) * inside


def planned_legs(robot: Any, pelvis: BSpline, times: np.ndarray) -> LegMotion:
    """The plan's pelvis translation and legs at `times` (bench.balance.LegMotion, the replay's
    input for moving legs): the pelvis spline sampled, the legs by inverse kinematics."""
    return _legs_for(robot, sample_pelvis(pelvis, times))


def _legs_for(robot: Any, pel: tuple) -> LegMotion:
    legs = StandingBody(robot).legs(*pel)
    return LegMotion(*pel, legs.q, legs.qd, legs.qdd)


def legs_from_file(robot: Any, raw: dict) -> Any:
    """A function times -> LegMotion for a motion file `raw` (load_motion's arrays) that holds a
    pelvis spline, else None (an upper-body plan: legs at standing)."""
    if "pelvis_spline_knots" not in raw:
        return None
    pelvis = BSpline(
        raw["pelvis_spline_knots"], raw["pelvis_spline_coefs"], int(raw["spline_degree"]), extrapolate=False
    )
    return lambda times: planned_legs(robot, pelvis, np.asarray(times, float))


def pelvis_spline(motion: Any):
    """The pelvis offsets BSpline a whole-body motion carries (its `extras`), else None."""
    ex = motion.extras
    if "pelvis_spline_knots" not in ex:
        return None
    from scipy.interpolate import BSpline

    return BSpline(np.asarray(ex["pelvis_spline_knots"]), np.asarray(ex["pelvis_spline_coefs"]), motion.spline.k)


def timeline_legs(robot: Any, motion: Any, tl: Any) -> LegMotion | None:
    """A whole-body motion's pelvis and legs at every step of a replay timeline (bench.replay.
    timeline: step k plays the motion at t_start + (k - n_settle) dt; before and after, the plan
    rests where its spline starts and ends), else None (an upper-body plan). A plan whose pelvis
    starts away from standing (a rest posture balanced by the hips) gets there from standing
    during the timeline's blend to the start posture, by the same quintic as the upper body."""
    pelvis = pelvis_spline(motion)
    if pelvis is None:
        return None
    times = motion.t_start + (np.arange(tl.steps) - tl.n_settle) * tl.dt
    pel = [np.array(a) for a in sample_pelvis(pelvis, times)]
    start = pel[0][0].copy()
    nb = int(getattr(tl, "n_blend", 0))
    if nb > 0 and np.abs(start).max() > 1e-12:
        s = np.arange(nb + 1) / nb
        shape = (
            10 * s**3 - 15 * s**4 + 6 * s**5,
            (30 * s**2 - 60 * s**3 + 30 * s**4) / (nb * tl.dt),
            (60 * s - 180 * s**2 + 120 * s**3) / (nb * tl.dt) ** 2,
        )
        for a, f in zip(pel, shape, strict=True):
            a[: nb + 1] = f[:, None] * start[None, :]
    return _legs_for(robot, tuple(pel))


def whole_body_plan_zmp(robot: Any, times: np.ndarray, tl: Any, legs: LegMotion, rows: np.ndarray):
    """bench.planzmp.PlanZmp of the commanded whole body at timeline steps `rows` (times [n] s):
    the upper body's (tl.q, qd, qdd, robot.upper_joint_names order) with the pelvis and the legs
    moving as `legs` (every step), free-flyer RNEA (bench.wholebodycheck's margin)."""
    from bench.planzmp import PlanZmp, hull_margin

    body = StandingBody(robot)
    pel = (legs.offset[rows], legs.offset_d[rows], legs.offset_dd[rows])
    ls = LegState(legs.q[rows], legs.qd[rows], legs.qdd[rows], None, None)
    Q, V, A = body.states((tl.q[rows], tl.qd[rows], tl.qdd[rows]), pel, ls)
    _, wrench = body.inverse_dynamics(Q, V, A)
    zmp = body.zmp(wrench)
    margin = hull_margin(np.nan_to_num(zmp), body.hull)
    margin[~np.isfinite(zmp[:, 0])] = mt.NO_SUPPORT_MARGIN_M
    return PlanZmp(np.asarray(times, float), zmp, margin)
