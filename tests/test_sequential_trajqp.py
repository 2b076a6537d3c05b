"""bench/trajqp.py: spline operators against scipy's own derivatives, exact refits, the QP wrapper."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from bench.motion import Motion
from bench.trajqp import SplineBasis, solve_qp

TIMES = np.arange(61) / 30.0


@pytest.mark.parametrize("make", [SplineBasis.clamped, SplineBasis.interpolating])
def test_design_matches_scipy_derivatives(make):
    basis = make(TIMES)
    rng = np.random.default_rng(0)
    c = rng.standard_normal((basis.n_coef, 3))
    spline = basis.spline(c)
    x = np.r_[np.linspace(TIMES[0], TIMES[-1], 777), TIMES[-1]]
    for nu in range(3):
        scale = np.abs(spline(x, nu=nu)).max()
        assert np.abs(basis.design(x, nu) @ c - spline(x, nu=nu)).max() <= 1e-10 * scale
    assert basis.design(x, 1).getnnz(axis=1).max() <= basis.degree + 1


def test_interpolating_basis_is_motion_from_samples():
    q = np.sin(3.0 * TIMES)[:, None] * np.array([1.0, -2.0])
    basis = SplineBasis.interpolating(TIMES)
    motion = Motion.from_samples(TIMES, q, ("a", "b"))
    assert np.allclose(basis.fit(TIMES, q), motion.spline.c, atol=1e-12)
    assert np.array_equal(basis.knots, motion.spline.t)


def test_coarser_basis_refits_exactly():
    fine = SplineBasis.clamped(TIMES)
    for step in (2, 3, 7):
        coarse = fine.coarser(step)
        assert set(coarse.breakpoints) <= set(fine.breakpoints)
        assert coarse.breakpoints[-1] == TIMES[-1]
        c = np.random.default_rng(step).standard_normal((coarse.n_coef, 2))
        cf = fine.refit(coarse, c)
        x = np.linspace(TIMES[0], TIMES[-1], 1001)
        for nu in range(3):
            assert np.allclose(fine.spline(cf)(x, nu=nu), coarse.spline(c)(x, nu=nu), atol=1e-7)


def test_solve_qp_projection_known_answer():
    # min ||x - (2, 2)||^2  s.t. x0 + x1 <= 1, x0 = 0.25  ->  x = (0.25, 0.75)
    P = sp.identity(2, format="csc") * 2.0
    sol = solve_qp(
        P, np.array([-4.0, -4.0]), A_eq=sp.csr_matrix([[1.0, 0.0]]), b_eq=np.array([0.25]),
        A_in=sp.csr_matrix([[1.0, 1.0]]), hi=np.array([1.0]),
    )  # fmt: skip
    assert sol.status == "solved"
    assert np.allclose(sol.x, [0.25, 0.75], atol=1e-7)


def test_solve_qp_reports_infeasible():
    sol = solve_qp(
        sp.identity(1, format="csc"), np.zeros(1), A_in=sp.csr_matrix([[1.0], [1.0]]),
        lo=np.array([1.0, -np.inf]), hi=np.array([np.inf, 0.0]),
    )  # fmt: skip
    assert sol.status == "infeasible"
