"""The closed-form GHO gain against the Lyapunov equation it solves, and against SciPy."""

import math

import numpy as np
import pytest
from scipy.linalg import solve_continuous_lyapunov

import pushjax

ORDERS = [2, 3, 4, 5, 6]
LAMBDAS = [0.5, 1.0, 5.0, 10.0, 20.0]


def _lyapunov_terms(n, lam):
    a = pushjax.shift_matrix(n)
    c = np.eye(1, n)
    s = np.asarray(pushjax.gho_gain_matrix(n, lam))
    return s, a, c


@pytest.mark.parametrize("n", ORDERS)
@pytest.mark.parametrize("lam", LAMBDAS)
def test_closed_form_solves_the_equation(n, lam):
    # -λS - AᵀS - SA + CᵀC = 0, in the GHO's natural scaling Δ S Δ with Δ = diag(λ^i),
    # where every entry is O(1) whatever λ is: residual below 1e-12.
    s, a, c = _lyapunov_terms(n, lam)
    residual = -lam * s - a.T @ s - s @ a + c.T @ c
    scale = np.diag(lam ** np.arange(1, n + 1))
    assert np.max(np.abs(scale @ residual @ scale)) < 1e-12 * lam
    # Unscaled, relative to the largest term of the equation.
    terms = max(np.max(np.abs(lam * s)), np.max(np.abs(a.T @ s)), 1.0)
    assert np.max(np.abs(residual)) < 1e-12 * terms


@pytest.mark.parametrize("n", ORDERS)
@pytest.mark.parametrize("lam", LAMBDAS)
def test_matches_scipy_lyapunov(n, lam):
    # (A + λ/2 I)ᵀ S + S (A + λ/2 I) = CᵀC is solve_continuous_lyapunov(a, q): a X + X aᴴ = q.
    s, a, c = _lyapunov_terms(n, lam)
    ref = solve_continuous_lyapunov((a + 0.5 * lam * np.eye(n)).T, c.T @ c)
    np.testing.assert_allclose(s, ref, rtol=1e-9, atol=1e-12 * np.max(np.abs(ref)))


@pytest.mark.parametrize("n", ORDERS)
@pytest.mark.parametrize("lam", LAMBDAS)
def test_gain_is_the_binomial_vector(n, lam):
    s, _, c = _lyapunov_terms(n, lam)
    binomial = np.array([math.comb(n, k) * lam**k for k in range(1, n + 1)])
    np.testing.assert_allclose(np.asarray(pushjax.gho_gain(n, lam)), binomial, rtol=1e-14)
    # S⁻¹Cᵀ by a linear solve agrees (S is ill-conditioned for large n, hence 1e-7).
    np.testing.assert_allclose(np.linalg.solve(s, c.T)[:, 0], binomial, rtol=1e-7)


def test_paper_gain_n4():
    lam = 10.0
    np.testing.assert_allclose(
        np.asarray(pushjax.gho_gain(4, lam)), [4 * lam, 6 * lam**2, 4 * lam**3, lam**4]
    )


def test_error_dynamics_have_a_repeated_pole_at_minus_lambda():
    # z-coordinates: ė = (A - K C) e; its characteristic polynomial is (p + λ)^n.
    for n in ORDERS:
        lam = 3.0
        k = np.asarray(pushjax.gho_gain(n, lam))
        a = pushjax.shift_matrix(n) - np.outer(k, np.eye(1, n)[0])
        np.testing.assert_allclose(np.poly(a), np.poly(-lam * np.ones(n)), rtol=1e-10)


def test_zero_lambda_is_zero_gain():
    assert np.all(np.asarray(pushjax.gho_gain(4, 0.0)) == 0.0)


@pytest.mark.parametrize("bad", [0, -1, 2.5, True])
def test_order_is_validated(bad):
    with pytest.raises(ValueError, match="observer order"):
        pushjax.gho_gain(bad, 1.0)
