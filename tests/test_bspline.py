"""Quartic B-spline basis: boundary conditions, design matrices, banded normal equations."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import BSpline

from bench import bspline


@pytest.fixture
def knots():
    return bspline.uniform_knots(2.0, 0.13)


def test_uniform_knots_clamped_and_even(knots):
    k = bspline.DEGREE
    assert np.all(knots[: k + 1] == 0.0) and np.all(knots[-k - 1 :] == 2.0)
    inner = np.diff(knots[k:-k])
    assert np.allclose(inner, inner[0]) and inner[0] <= 0.13


def test_rest_coefficients_give_eq3_boundary_conditions(knots):
    rng = np.random.default_rng(0)
    j = 3
    q0, qf = rng.normal(size=j), rng.normal(size=j)
    free = rng.normal(size=(bspline.n_coefficients(knots) - 2 * bspline.N_FIXED, j))
    s = bspline.spline(knots, bspline.rest_coefficients(free, q0, qf))
    assert np.allclose(s(0.0), q0) and np.allclose(s(2.0), qf)
    for nu in (1, 2):
        assert np.allclose(s(0.0, nu), 0.0, atol=1e-9) and np.allclose(s(2.0, nu), 0.0, atol=1e-9)
    # the third derivative is free: the fourth coefficient really moves the trajectory
    assert np.abs(s(0.0, 3)).max() > 1e-3


def test_basis_matches_scipy_spline_and_local_blocks(knots):
    rng = np.random.default_rng(1)
    t = np.concatenate([[0.0, 2.0], knots[5:-5], rng.uniform(0, 2, 50)])
    bas = bspline.basis(knots, t)
    C = rng.normal(size=(bspline.n_coefficients(knots), 4))
    s = BSpline(knots, C, bspline.DEGREE)
    for nu, local in enumerate((bas.b, bas.bd, bas.bdd)):
        assert np.allclose(bspline.evaluate(bas, C, nu), s(t, nu), atol=1e-9)
        # the k + 1 local values starting at `span` hold the whole row
        dense = bas.matrices[nu].toarray()
        rebuilt = np.zeros_like(dense)
        for n in range(len(t)):
            rebuilt[n, bas.span[n] : bas.span[n] + 5] = local[n]
        assert np.allclose(rebuilt, dense)
    assert np.allclose(bas.b.sum(axis=1), 1.0)  # partition of unity


def test_derivative_coefficients_bound_the_speed_everywhere(knots):
    rng = np.random.default_rng(2)
    C = rng.normal(size=(bspline.n_coefficients(knots), 2))
    a, dknots = bspline.derivative_coefficients(knots)
    v = a[:, None] * np.diff(C, axis=0)
    der = BSpline(dknots, v, bspline.DEGREE - 1)
    t = np.linspace(0, 2, 4001)
    assert np.allclose(der(t), BSpline(knots, C, bspline.DEGREE)(t, 1), atol=1e-9)
    assert np.all(np.abs(der(t)) <= np.abs(v).max(axis=0) + 1e-12)  # convex hull


def _band_to_dense(ab):
    n = ab.shape[1]
    out = np.zeros((n, n))
    for d in range(ab.shape[0]):
        idx = np.arange(n - d)
        out[idx + d, idx] = ab[d, : n - d]
        out[idx, idx + d] = ab[d, : n - d]
    return out


@pytest.mark.parametrize("layout", ["rsa", "rsab", "rasb"])
def test_band_assembler_equals_dense_sum(knots, layout):
    rng = np.random.default_rng(3)
    j = 3
    nc = bspline.n_coefficients(knots)
    m = bspline.n_intervals(knots)
    t = rng.uniform(0, 2, 120)
    bas = bspline.basis(knots, t)
    B = bas.matrices[0].toarray()
    ba = bspline.BandAssembler(nc, j)
    ab = ba.zeros()
    dense = np.zeros((nc * j, nc * j))
    if layout == "rsa":
        w = rng.uniform(size=(len(t), j))
        for a in range(j):
            dense[a::j, a::j] = B.T @ (w[:, a, None] * B)
        ba.add(ab, bspline.diag_blocks(bas.span, bas.b, bas.b, w, m), "rsa")
    elif layout == "rsab":
        M = rng.normal(size=(len(t), j, j))
        M = M + M.transpose(0, 2, 1)
        for n in range(len(t)):
            dense += np.kron(np.outer(B[n], B[n]), M[n])
        ba.add(ab, bspline.kron_blocks(bas.span, bas.b, bas.b, M, m), "rsab")
    else:
        G = rng.normal(size=(len(t), 5 * j))
        for n in range(len(t)):
            s = bas.span[n] * j
            dense[s : s + 5 * j, s : s + 5 * j] += np.outer(G[n], G[n])
        iv, blocks = bspline.grouped_products_compact(bas.span, G, G)
        ba.add(ab, blocks, "rasb", iv)
    assert np.allclose(_band_to_dense(ab), dense, atol=1e-10)
    # the free part is the dense matrix without the first/last three coefficients' rows and columns
    nf = bspline.N_FIXED * j
    assert np.allclose(_band_to_dense(ba.free(ab)), dense[nf:-nf, nf:-nf], atol=1e-10)


def test_derivative_operator_equals_scipys_derivative_spline():
    """The sparse derivative coefficients a_i (C[i+1] - C[i]) and knots against scipy's own
    derivative spline, on uneven clamped knots."""
    from scipy.interpolate import BSpline

    inner = np.cumsum(np.r_[0.0, np.random.default_rng(4).uniform(0.02, 0.07, 40)])
    knots = np.r_[np.zeros(4), inner, np.full(4, inner[-1])]
    nc = bspline.n_coefficients(knots)
    C = np.random.default_rng(5).normal(size=(nc, 3))
    der = BSpline(knots, C, bspline.DEGREE).derivative(1)
    a, dknots = bspline.derivative_coefficients(knots)
    np.testing.assert_allclose(a[:, None] * np.diff(C, axis=0), der.c[: nc - 1], rtol=1e-12, atol=1e-10)
    np.testing.assert_array_equal(dknots, der.t)
