"""The frictionless (μ = 0) 6-state system built in sympy from docs/model.md's equations.

Its Lie derivatives and observability codistribution, up to words of length 3 over
(f, g_T, g_N), must equal pushjax's `jax.jacfwd` ones to 1e-10 at random states, for
the corrected drift and the paper's printed one. The sympy model is typed here from
docs/model.md ("Frictionless contact", "Observability"), with ρ² from the independent
polygon reference in `conftest.py` and d from the edge's line equation, so it shares
nothing with pushjax's code.
"""

import functools
import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import sympy as sp
from conftest import polygon_reference

import pushjax
from pushjax import PAPER_HEPTAGON

ORDER = 3


def _edge_distance(vertices, centroid):
    a, b = np.asarray(vertices[0], float), np.asarray(vertices[1], float)
    t = (b - a) / np.linalg.norm(b - a)
    return abs((a - centroid)[0] * t[1] - (a - centroid)[1] * t[0])


def sympy_system(r, d, rho, drift):
    """State, fields (f, g_T, g_N) and outputs of the paper's system, in sympy."""
    s, u, w, vT, vFT, vFN = x = sp.symbols("s u omega v_T v_FT v_FN", real=True)
    D = u**2 + rho**2
    # docs/model.md: K = a_Fn - 2ω(v_T - v_FT) + (r + d)ω², a_Fn = -a_FN, v_Fn = -v_FN.
    K0 = -2 * w * (vT - vFT) + (r + d) * w**2
    finger = [w * vFN, -w * vFT] if drift == "corrected" else [0, 0]
    f = sp.Matrix([r * w, vT - vFT - (r + d) * w, u * K0 / D, w * (u * w + vFN), *finger])
    g_T = sp.Matrix([0, 0, 0, 0, 1, 0])
    g_N = sp.Matrix([0, 0, -u / D, 0, 0, 1])
    return sp.Matrix(x), [f, g_T, g_N], [s, vFT, vFN]


def sympy_observation_space(x, fields, outputs, order):
    """Rows in pushjax's order: words by length then lexicographic, then outputs."""

    def lie(h, field):
        return (sp.Matrix([h]).jacobian(x) * field)[0]

    table = {(): list(outputs)}
    rows = list(outputs)
    for k in range(1, order + 1):
        for word in itertools.product(range(len(fields)), repeat=k):
            inner = table[word[1:]]
            table[word] = [lie(h, fields[word[0]]) for h in inner]
            rows.extend(table[word])
    matrix = sp.Matrix(rows).jacobian(x)
    return sp.lambdify(list(x), rows, "numpy"), sp.lambdify(list(x), matrix, "numpy")


@pytest.fixture(scope="module")
def heptagon():
    area, centroid, rho2 = polygon_reference(PAPER_HEPTAGON)
    r = 1.0
    d = _edge_distance(PAPER_HEPTAGON, centroid)
    system = pushjax.PushSystem(PAPER_HEPTAGON, edge=0, finger_radius=r, support_mu=0.0)
    return system, r, d, float(np.sqrt(rho2))


@pytest.fixture(scope="module")
def states(heptagon):
    """14 random states, then the two where words of length <= 3 lose rank (u = ±ρ,
    ω = 0, v_T = v_FT)."""
    system, _, _, rho = heptagon
    rng = np.random.default_rng(20240603)
    n = 14
    random = np.stack(
        [
            rng.uniform(-3, 3, n),
            rng.uniform(float(system.u_lo), float(system.u_hi), n),
            rng.uniform(-4, 4, n),
            rng.uniform(-10, 10, n),
            rng.uniform(-10, 10, n),
            rng.uniform(-10, 10, n),
        ],
        axis=-1,
    )
    special = np.array([[0.3, u, 0.0, 0.0, 0.0, 1.0] for u in (-rho, rho)])
    return np.concatenate([random, special])


@functools.cache
def _evaluate(drift):
    """Jitted, vmapped (values, codistribution) at ORDER, compiled once per drift."""

    @jax.jit
    @functools.partial(jax.vmap, in_axes=(None, 0))
    def evaluate(model, z):
        return (
            pushjax.observation_space(model, ORDER)(z),
            pushjax.observability_codistribution(model, z, ORDER),
        )

    return evaluate


@pytest.mark.parametrize("drift", ["corrected", "printed"])
def test_codistribution_matches_sympy(heptagon, states, drift):
    system, r, d, rho = heptagon
    x, fields, outputs = sympy_system(r, d, rho, drift)
    values_ref, matrix_ref = sympy_observation_space(x, fields, outputs, ORDER)
    model = pushjax.frictionless_contact_system(system, drift=drift)
    assert not model.params.support_friction
    values, matrix = (np.asarray(a) for a in _evaluate(drift)(model, jnp.asarray(states)))
    assert matrix.shape == (len(states), 3 * (1 + 3 + 9 + 27), 6)
    for k, z in enumerate(states):
        v_ref = np.asarray(values_ref(*z), dtype=float)
        m_ref = np.asarray(matrix_ref(*z), dtype=float)
        np.testing.assert_allclose(values[k], v_ref, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(matrix[k], m_ref, rtol=1e-10, atol=1e-10)
    # Rows are labelled in the same order.
    labels = pushjax.codistribution_labels(model, ORDER)
    assert labels[:3] == ["s", "v_FT", "v_FN"]
    assert labels[3 * (1 + 3) + 3 * (2 * 3 + 0)] == "L_g_a_FN L_f s"


def test_order3_deficit_is_lifted_by_the_papers_order4_word(heptagon, states):
    """At u = ±ρ, ω = 0, v_T = v_FT, words of length <= 3 span only 5 directions; the
    paper's d L_gN L_f L_gN L_f s (a word of length 4) completes the rank."""
    system, r, d, rho = heptagon
    model = pushjax.frictionless_contact_system(system)
    _, matrix = _evaluate("corrected")(model, jnp.asarray(states))
    rows = pushjax.codistribution_row_scales(model, ORDER)
    rank = jax.vmap(lambda m: pushjax.observability_rank(m, rows, model.state_scales).rank)
    ranks = np.asarray(rank(matrix))
    np.testing.assert_array_equal(ranks[:-2], 6)
    np.testing.assert_array_equal(ranks[-2:], 5)
    f, g_N, s = model.field(0), model.field(2), model.output(0)
    word = pushjax.lie_sequence(s, [g_N, f, g_N, f])
    extra = np.asarray(jax.jit(jax.vmap(jax.grad(word)))(jnp.asarray(states[-2:])))
    # d/du of r(r+d)u(u²-ρ²)/(u²+ρ²)³ at u = ±ρ is r(r+d)/(4ρ⁴).
    np.testing.assert_allclose(extra[:, 1], r * (r + d) / (4 * rho**4), rtol=1e-12)
    for m, e in zip(np.asarray(matrix[-2:]), extra, strict=True):
        full = np.concatenate([m, e[None]]) * np.asarray(model.state_scales)
        assert np.linalg.matrix_rank(full, tol=1e-9 * np.linalg.norm(full, 2)) == 6
