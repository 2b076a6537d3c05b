"""Share a floor wrench between the feet the way flat soles can carry it.

A foot pressed flat on the floor pushes only through its sole: the force at each sole corner lies
in the friction cone (normal force >= 0), so the foot's own moment is bounded by its centre of
pressure staying inside the sole. The least-norm split of a whole-body moment between two foot
wrenches ignores that: it puts a roll moment into each ankle (tens of N m on G1, whose soles
carry a few) instead of into a difference of the feet's normal forces, and the legs' feed-forward
then rolls the feet onto their edges. Here the wrench is the sum of corner forces, each a
non-negative combination of the edges of a linearised friction cone (a pyramid), found by
regularised non-negative least squares (scipy's NNLS): the closest realisable wrench, and among
realisable ones the smallest, evenly spread corner forces.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import nnls


def pyramid_edges(mu: float) -> np.ndarray:
    """Edges [4, 3] (unit vectors, world axes, floor normal +Z) of the four-edge friction pyramid
    |f_x| + |f_y| <= mu f_z / sqrt(2): a diamond inscribed in the cone of coefficient mu (its
    tips, along x and y, reach 0.71 mu f_z; its diagonals 0.5 mu f_z)."""
    a = mu / np.sqrt(2.0)
    e = np.array([[a, 0, 1], [-a, 0, 1], [0, a, 1], [0, -a, 1]], float)
    return e / np.linalg.norm(e, axis=1, keepdims=True)


class CornerForces:
    """Corner forces whose generalised force on the base supplies given wrenches.

    generator [K, 3, 6]: J_k[:, :6], the base columns of corner k's translational Jacobian
    (world axes), so that J_k[:, :6]^T f is the corner force's generalised force on the base.
    Moment rows are divided by `length_m` so a residual weighs the same in both; `reg` weighs the
    corner forces' norm against the residual (both in N). The regularised least-squares solution
    x = A^T (A A^T + reg^2 I)^-1 b (one product with a matrix made once) is kept where no edge
    weight comes out negative (it is then the NNLS solution too); NNLS solves the others.
    """

    def __init__(self, generator: np.ndarray, edges: np.ndarray, length_m: float = 0.1, reg: float = 1e-3):
        self.K, self.edges = len(generator), np.asarray(edges, float)
        cols = np.einsum("kid,ei->ked", generator, self.edges).reshape(self.K * len(self.edges), 6)
        self.scale = np.r_[np.ones(3), np.full(3, 1.0 / length_m)]
        self.A = (cols * self.scale).T  # [6, K E]
        self.reg = reg
        self.P = self.A.T @ np.linalg.inv(self.A @ self.A.T + reg**2 * np.eye(6))  # [K E, 6]

    def solve(self, wrenches: np.ndarray) -> np.ndarray:
        """Forces [N, K, 3] for wrenches [N, 6] (3 forces in N, 3 moments in N m)."""
        b = np.atleast_2d(np.asarray(wrenches, float)) * self.scale
        x = b @ self.P.T
        negative = np.flatnonzero(x.min(axis=1) < 0.0)
        if len(negative):
            n = self.A.shape[1]
            A = np.vstack([self.A, self.reg * np.eye(n)])
            for i in negative:
                x[i], _ = nnls(A, np.r_[b[i], np.zeros(n)], maxiter=50 * n)
        return np.einsum("nke,ei->nki", x.reshape(len(b), self.K, len(self.edges)), self.edges)


def corner_forces(generator: np.ndarray, wrench: np.ndarray, edges: np.ndarray, **kwargs) -> np.ndarray:
    """Corner forces [K, 3] for one wrench [6] (see `CornerForces`)."""
    return CornerForces(generator, edges, **kwargs).solve(wrench)[0]
