"""Observability: Lie-derivative trees, the rank test, the paper's systems, Theorem 3.

References used here, each independent of the code under test:
- `lie_sequence` word by word (one nested `jvp` per word) for `lie_derivative_tree`;
- the Kalman observability matrix for linear systems;
- the paper's closed-form differentials (proof of Theorem 3, Section 4);
- pushjax's simulator fields (`pushjax._model._dynamics`) and its contact frame for the
  observability fields and the erratum;
- det ∂Φ/∂x derived by sympy in the test from the model's equations (and the README's
  closed form checked against it symbolically).
"""

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import sympy as sp

import pushjax
from pushjax import PAPER_HEPTAGON

#: A second 7-gon (convex, edge 0 pushed), unlike the heptagon in shape and size.
OTHER_HEPTAGON = [
    [0.0, 0.0],
    [4.0, -0.5],
    [5.5, 1.5],
    [5.0, 4.0],
    [2.0, 5.0],
    [-1.0, 3.5],
    [-1.5, 1.0],
]


def _system(vertices=PAPER_HEPTAGON, mu=0.0, contact_mu=0.0):
    return pushjax.PushSystem(
        vertices, edge=0, finger_radius=1.0, support_mu=mu, contact_mu=contact_mu
    )


def _random_states(system, n, seed, dim=6, omega=4.0, speed=10.0):
    """States on the edge, |ω| ≤ `omega` rad/s, velocities ≤ `speed` cm/s."""
    rng = np.random.default_rng(seed)
    cols = [
        rng.uniform(-3, 3, n),
        rng.uniform(float(system.u_lo), float(system.u_hi), n),
        rng.uniform(-omega, omega, n),
    ]
    cols += [rng.uniform(-speed, speed, n) for _ in range(dim - 3)]
    return jnp.asarray(np.stack(cols, axis=-1))


_REPORT = eqx.filter_jit(pushjax.observability_report)
_CODISTRIBUTION = eqx.filter_jit(pushjax.observability_codistribution)


def _batched_report(order):
    return jax.jit(
        jax.vmap(lambda m, x: pushjax.observability_report(m, x, order), in_axes=(None, 0))
    )


# -- Lie-derivative trees ----------------------------------------------------------------


def _toy_fields(x):
    return jnp.stack(
        [
            jnp.array([x[1], -jnp.sin(x[0]) + x[2] ** 2, x[0] * x[1]]),
            jnp.array([0.0, 1.0 + x[0] ** 2, jnp.cos(x[2])]),
        ]
    )


def test_lie_words_order_and_count():
    words = pushjax.lie_words(3, 2)
    assert words[:4] == ((), (0,), (1,), (2,))
    assert words[4:7] == ((0, 0), (0, 1), (0, 2))
    assert len(pushjax.lie_words(3, 4)) == 1 + 3 + 9 + 27 + 81
    with pytest.raises(ValueError, match="order"):
        pushjax.lie_words(2, -1)


def test_lie_derivative_tree_equals_lie_sequence():
    h = lambda x: jnp.stack([x[0] * x[2], jnp.exp(x[1])])  # noqa: E731
    tree = pushjax.lie_derivative_tree(h, _toy_fields, 3)
    x = jnp.array([0.3, -0.7, 1.1])
    fields = [lambda x, i=i: _toy_fields(x)[i] for i in range(2)]
    words = pushjax.lie_words(2, 3)

    @jax.jit
    def both(x):
        refs = [pushjax.lie_sequence(h, [fields[i] for i in word])(x) for word in words]
        return tree(x), jnp.stack(refs)

    values, refs = both(x)
    assert values.shape == (len(words), 2)
    # The same derivatives by different jvp nestings: round-off of O(1-10) values.
    np.testing.assert_allclose(values, refs, rtol=1e-13, atol=1e-13)


# -- the rank test -------------------------------------------------------------------------


def test_rank_of_zero_matrix_is_finite():
    # The edge of the normalisation guard: sigma_max = 0.
    rep = pushjax.observability_rank(jnp.zeros((5, 3)))
    assert int(rep.rank) == 0
    assert np.all(np.isfinite(rep.normalised_singular_values))
    assert np.isinf(rep.condition_number)
    assert float(rep.tolerance) == 0.0


def test_rank_tolerance_rule_and_scaling():
    m = jnp.diag(jnp.array([1.0, 1e-3, 1e-14]))
    rep = pushjax.observability_rank(m)
    eps = np.finfo(float).eps
    np.testing.assert_allclose(rep.rtol, 1e3 * 3 * eps)
    np.testing.assert_allclose(rep.tolerance, rep.rtol * 1.0)
    assert int(rep.rank) == 2
    np.testing.assert_allclose(rep.normalised_singular_values, [1.0, 1e-3, 1e-14])
    # Column scaling that undoes the small entries makes the matrix the identity.
    rep = pushjax.observability_rank(m, column_scales=jnp.array([1.0, 1e3, 1e14]))
    assert int(rep.rank) == 3
    np.testing.assert_allclose(rep.condition_number, 1.0)


# -- linear systems: the Kalman rank -------------------------------------------------------


def _kalman_rank(A, C):
    n = A.shape[0]
    obs = np.vstack([C @ np.linalg.matrix_power(A, k) for k in range(n)])
    return np.linalg.matrix_rank(obs)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_linear_rank_equals_kalman_rank(seed):
    rng = np.random.default_rng(seed)
    n = 4
    A = rng.normal(size=(n, n))
    B = rng.normal(size=(n, 2))
    C = rng.normal(size=(1, n))
    system = pushjax.linear_system(A, B, C)
    x = jnp.asarray(rng.normal(size=n))
    rep = _REPORT(system, x, n - 1)
    assert int(rep.rank) == _kalman_rank(A, C) == n
    # Rows of the linear codistribution are C A^k (and zeros from the constant g_i).
    matrix = np.asarray(_CODISTRIBUTION(system, x, 2))
    labels = pushjax.codistribution_labels(system, 2)
    np.testing.assert_allclose(matrix[labels.index("L_f L_f y0")], (C @ A @ A)[0], rtol=1e-12)
    np.testing.assert_allclose(matrix[labels.index("L_g_a1 L_f y0")], 0.0, atol=1e-12)


def test_unobservable_linear_system_has_the_right_deficit():
    # Two decoupled blocks; the output sees only the first, so the 3-state second
    # block is unobservable: rank 2 = 5 - 3, whatever the input fields.
    rng = np.random.default_rng(7)
    A = np.zeros((5, 5))
    A[:2, :2] = [[0.0, 1.0], [-2.0, -0.3]]
    A[2:, 2:] = rng.normal(size=(3, 3))
    B = np.zeros((5, 1))
    B[1, 0] = B[3, 0] = 1.0
    C = np.array([[1.0, 0.0, 0.0, 0.0, 0.0]])
    system = pushjax.linear_system(A, B, C)
    rep = _REPORT(system, jnp.asarray(rng.normal(size=5)), 4)
    assert _kalman_rank(A, C) == 2
    assert int(rep.rank) == 2
    assert int(rep.dimension) == 5
    # The unobservable block's rows are exact zeros; what is left is SVD round-off.
    assert float(rep.normalised_singular_values[2]) < 1e-13


def test_no_recompile_for_a_new_system_of_the_same_shape():
    @eqx.filter_jit
    @eqx.debug.assert_max_traces(max_traces=1)
    def report(system, x):
        return pushjax.observability_report(system, x, 2)

    for seed in range(3):
        rng = np.random.default_rng(seed)
        system = pushjax.linear_system(rng.normal(size=(3, 3)), np.zeros((3, 1)), [[1, 0, 0]])
        report(system, jnp.ones(3))


# -- the paper's fields against the simulator's --------------------------------------------


def _world_inputs(system, x, a_T, a_N):
    """World-frame v_F, a_F from contact-frame components (N = -n)."""
    _, n, t = pushjax.contact_frame(system, x[0])
    v_F = x[-2] * t - x[-1] * n
    a_F = a_T * t - a_N * n
    return v_F, a_F


@pytest.mark.parametrize("mu", [0.0, 0.3])
@pytest.mark.parametrize("kind", ["frictionless", "sliding+", "sliding-", "rolling"])
def test_fields_match_the_simulator(kind, mu):
    system = _system(mu=mu, contact_mu=0.0 if kind == "frictionless" else 0.4)
    if kind == "rolling":
        model = pushjax.rolling_contact_system(system)
    elif kind == "frictionless":
        model = pushjax.frictionless_contact_system(system)
    else:
        model = pushjax.sliding_contact_system(system, sigma=1 if kind == "sliding+" else -1)
    sigma_mu = {"sliding+": 0.4, "sliding-": -0.4}.get(kind, 0.0)
    states = _random_states(system, 5, seed=3, dim=model.num_states)
    a = jnp.asarray(np.random.default_rng(4).normal(scale=10.0, size=(5, 2)))

    @jax.jit
    @jax.vmap
    def both(x, a):
        x_dot = model.drift(x) + a @ model.inputs(x)
        v_F, a_F = _world_inputs(system, x, a[0], a[1])
        if kind == "rolling":
            return x_dot[:3], pushjax.rolling_vector_field(system, x[:3], v_F, a_F)[0]
        return x_dot[:4], pushjax.sliding_vector_field(system, x[:4], v_F, a_F, sigma_mu)[0]

    x_dot, ref = both(states, a)
    # Two formulations of one field (|x_dot| up to ~1e2): round-off.
    np.testing.assert_allclose(x_dot, ref, rtol=1e-12, atol=1e-12)


def test_erratum_finger_velocity_drift_from_the_contact_frame():
    # A constant world finger velocity seen in the turning frame (T, N = -n) at
    # s(t) with ds/dt = r ω: d/dt v_FT = ω v_FN and d/dt v_FN = -ω v_FT.
    system = _system()
    model = pushjax.frictionless_contact_system(system)
    printed = pushjax.frictionless_contact_system(system, drift="printed")
    v_F = jnp.array([1.3, -4.0])

    def components(s):
        _, n, t = pushjax.contact_frame(system, s)
        return jnp.stack([v_F @ t, -(v_F @ n)])

    for s, omega in [(0.4, 0.7), (2.0, -1.9)]:
        v_FT, v_FN = components(s)
        x = jnp.array([s, 0.5, omega, 3.0, v_FT, v_FN])
        rate = jax.jvp(components, (s,), (system.finger_radius * omega,))[1]
        np.testing.assert_allclose(model.drift(x)[4:], rate, rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(rate, [omega * v_FN, -omega * v_FT], rtol=1e-13)
        np.testing.assert_array_equal(printed.drift(x)[4:], 0.0)
        np.testing.assert_array_equal(printed.drift(x)[:4], model.drift(x)[:4])


# -- closed forms of the paper ----------------------------------------------------------------


def _paper_words(model):
    f, g_N, s = model.field(0), model.field(2), model.output(0)
    return {
        "LgN Lf s": pushjax.lie_sequence(s, [g_N, f]),
        "Lf LgN Lf s": pushjax.lie_sequence(s, [f, g_N, f]),
        "LgN Lf LgN Lf s": pushjax.lie_sequence(s, [g_N, f, g_N, f]),
    }


@pytest.mark.parametrize("drift", ["corrected", "printed"])
def test_paper_closed_form_differentials(drift):
    system = _system()
    model = pushjax.frictionless_contact_system(system, drift=drift)
    r, d, rho = (float(a) for a in (system.finger_radius, system.d, system.rho))
    words = _paper_words(model)

    @jax.jit
    @jax.vmap
    def evaluate(x):
        return (
            words["LgN Lf s"](x),
            jax.grad(words["LgN Lf s"])(x),
            jax.grad(words["Lf LgN Lf s"])(x),
            words["LgN Lf LgN Lf s"](x),
        )

    states = _random_states(system, 6, seed=11)
    value, grad, grad3, value4 = (np.asarray(a) for a in evaluate(states))
    u = np.asarray(states[:, 1])
    D = u**2 + rho**2
    # Closed forms against autodiff: round-off (one more derivative, one more digit).
    np.testing.assert_allclose(value, -r * u / D, rtol=1e-13)
    np.testing.assert_allclose(grad[:, 1], r * (u**2 - rho**2) / D**2, rtol=1e-12)
    np.testing.assert_allclose(np.delete(grad, 1, axis=1), 0.0, atol=1e-15)
    np.testing.assert_allclose(grad3[:, 3], r * (u**2 - rho**2) / D**2, rtol=1e-12)
    # Not linearisable (Section 4): L_gN L_f L_gN L_f s = r(r+d)u(u²-ρ²)/(u²+ρ²)³.
    np.testing.assert_allclose(value4, r * (r + d) * u * (u**2 - rho**2) / D**3, rtol=1e-12)


def test_not_linearisable_word_vanishes_only_at_zero_and_plus_minus_rho():
    system = _system()
    model = pushjax.frictionless_contact_system(system)
    rho = float(system.rho)
    word = jax.jit(jax.vmap(_paper_words(model)["LgN Lf LgN Lf s"]))
    u = np.linspace(float(system.u_lo), float(system.u_hi), 2001)
    x = np.zeros((u.size, 6))
    x[:, 1], x[:, 2], x[:, 3] = u, 0.8, 2.0
    values = np.asarray(word(jnp.asarray(x)))
    sign_changes = u[np.flatnonzero(np.diff(np.sign(values)) != 0)]
    np.testing.assert_allclose(sign_changes, [-rho, 0.0, rho], atol=u[1] - u[0])
    at = np.array([[0.0, z, 0.8, 2.0, 0.0, 0.0] for z in (-rho, 0.0, rho)])
    # u² - ρ² at u = ±ρ is round-off of ρ² (~1e-15 for ρ² ~ 5 cm²).
    np.testing.assert_allclose(word(jnp.asarray(at)), 0.0, atol=1e-15)


# -- Theorem 3 ----------------------------------------------------------------------------------


def test_theorem3_rank_with_support_friction():
    """Rank 6 at order 3 on sampled states of two 7-gons with support friction μ = 0.3;
    the friction-free rows of the paper's proof keep their closed forms."""
    order = 3

    @jax.jit
    @functools.partial(jax.vmap, in_axes=(None, 0))
    def evaluate(model, x):
        matrix = pushjax.observability_codistribution(model, x, order)
        rows = pushjax.codistribution_row_scales(model, order)
        report = pushjax.observability_rank(matrix, rows, model.state_scales)
        values = pushjax.observation_space(model.localised(x, order), order)(x)
        return report, values, matrix

    worst = []
    for k, vertices in enumerate([PAPER_HEPTAGON, OTHER_HEPTAGON]):
        system = _system(vertices, mu=0.3)
        model = pushjax.frictionless_contact_system(system)
        assert model.params.support_friction
        states = _random_states(system, 24, seed=100 + k)
        rep, values, matrix = evaluate(model, states)
        assert np.all(np.asarray(rep.rank) == 6), np.asarray(rep.rank)
        worst.append(float(np.min(rep.normalised_singular_values[:, -1])))
        labels = pushjax.codistribution_labels(model, order)
        r, rho = float(system.finger_radius), float(system.rho)
        u = np.asarray(states[:, 1])
        D = u**2 + rho**2
        i = labels.index("L_g_a_FN L_f s")
        # These rows are friction-free, but their derivatives run through the localised
        # friction polynomial, whose terms cancel here: round-off of its size.
        np.testing.assert_allclose(values[:, i], -r * u / D, rtol=1e-12)
        np.testing.assert_allclose(matrix[:, i, 1], r * (u**2 - rho**2) / D**2, rtol=1e-10)
        i = labels.index("L_f L_g_a_FN L_f s")
        np.testing.assert_allclose(matrix[:, i, 3], r * (u**2 - rho**2) / D**2, rtol=1e-10)
    # Rank 6 with margin: the rank threshold is `default_rtol` ~ 1e-12 (1e3 max(R, n) ε).
    assert min(worst) > 1e-6, worst


@pytest.mark.parametrize("kind", ["rolling", "sliding"])
def test_rolling_and_sliding_have_full_rank(kind):
    system = _system(contact_mu=0.4)
    if kind == "rolling":
        model = pushjax.rolling_contact_system(system)
    else:
        model = pushjax.sliding_contact_system(system, sigma=-1)
    states = _random_states(system, 32, seed=5, dim=model.num_states)
    rep = _batched_report(3)(model, states)
    assert np.all(np.asarray(rep.rank) == model.num_states)
    assert int(rep.dimension[0]) == (5 if kind == "rolling" else 6)


# -- the GHO map -----------------------------------------------------------------------------------


def _sympy_gho_det_frictionless(printed):
    """det ∂Φ/∂(s, u, ω, v_T) of the μ = 0 6-state system, derived here by sympy.

    The drift is typed from the model (docs/model.md "Frictionless contact" and
    "Observability", a_F = 0, N = -n so v_Fn = -v_FN), sharing nothing with pushjax:
    Φ = (s, L_f s, L_f² s, L_f³ s) by repeated Lie derivatives, then the determinant of
    its Jacobian in the first four states. Returns the symbols and the determinant.
    """
    r, d, rho = sp.symbols("r d rho", positive=True)
    s, u, w, vT, vFT, vFN = x = sp.symbols("s u omega v_T v_FT v_FN", real=True)
    K0 = -2 * w * (vT - vFT) + (r + d) * w**2
    finger = [0, 0] if printed else [w * vFN, -w * vFT]  # the erratum: the frame turns
    f = sp.Matrix(
        [r * w, vT - vFT - (r + d) * w, u * K0 / (u**2 + rho**2), w * (u * w + vFN), *finger]
    )
    phi = [s]
    for _ in range(3):
        phi.append(sp.expand((sp.Matrix([phi[-1]]).jacobian(x) * f)[0]))
    det = sp.Matrix(phi).jacobian([s, u, w, vT]).det(method="berkowitz")
    return (r, d, rho, *x), det


def _gho_det_frictionless(r, d, rho, x, printed=False):
    """The closed form of det ∂Φ/∂(s, u, ω, v_T), μ = 0 (the README, "Observability")."""
    _, u, w, vT, vFT, vFN = x
    c, z = r + d, vT - vFT
    q = (
        -3 * c**2 * w**2 * rho**4
        - 8 * c**2 * w**2 * rho**2 * u**2
        + 3 * c**2 * w**2 * u**4
        + 8 * w**2 * rho**2 * u**2 * (rho**2 + u**2)
        + c * w * z * (10 * rho**4 + 20 * rho**2 * u**2 - 6 * u**4)
        - 8 * rho**2 * (rho**2 + u**2) * z**2
    )
    if printed:
        q = q + 4 * w * u * vFN * (rho**4 - u**4)
    return w**2 * r**3 * q / (rho**2 + u**2) ** 4


@pytest.mark.parametrize("drift", ["corrected", "printed"])
def test_gho_jacobian_determinant_closed_form(drift):
    """pushjax's det ∂Φ/∂x equals the sympy derivation, and so does the closed form."""
    printed = drift == "printed"
    symbols, det = _sympy_gho_det_frictionless(printed)
    # The closed form is the sympy determinant exactly (a rational identity).
    closed = _gho_det_frictionless(*symbols[:3], symbols[3:], printed)
    assert sp.cancel(sp.together(det - closed)) == 0
    system = _system()
    model = pushjax.frictionless_contact_system(system, drift=drift)
    r, d, rho = (float(a) for a in (system.finger_radius, system.d, system.rho))
    jac = jax.jit(jax.vmap(lambda m, x: pushjax.gho_jacobian(m, x), in_axes=(None, 0)))
    states = _random_states(system, 8, seed=21)
    jacobians = np.asarray(jac(model, states))
    dets = np.linalg.det(jacobians)
    reference = sp.lambdify(symbols, det, "numpy")
    ref = np.array([reference(r, d, rho, *np.asarray(x)) for x in states])
    # Round-off: an LU determinant of an n×n matrix is good to ~n κ ε relative (κ its
    # condition number, < 1e3 here), with a factor 10 of slack.
    bound = 10 * 4 * np.linalg.cond(jacobians) * np.finfo(float).eps
    assert np.all(np.abs(dets - ref) <= bound * np.abs(ref)), (dets, ref)
    # Singular at ω = 0 (Φ's rows 2-4 all lie along dω there).
    x = states[0].at[2].set(0.0)
    cond = jax.jit(pushjax.gho_conditioning)(model, x)
    assert int(cond.rank) < 4 and float(cond.determinant) == 0.0


def test_rolling_gho_determinant_closed_form():
    system = _system()
    model = pushjax.rolling_contact_system(system)
    r, d, rho = (float(a) for a in (system.finger_radius, system.d, system.rho))
    states = _random_states(system, 4, seed=8, dim=5)
    jac = jax.jit(jax.vmap(lambda x: pushjax.gho_jacobian(model, x)))(states)
    u, w = np.asarray(states[:, 1]), np.asarray(states[:, 2])
    D = u**2 + d**2 + rho**2
    ref = -(r**3) * w**2 * (d**2 + rho**2 - u**2) / D**2
    # An LU determinant of a 3×3: round-off times its condition number.
    np.testing.assert_allclose(np.linalg.det(np.asarray(jac)), ref, rtol=1e-11)


# -- Taylor substitution -------------------------------------------------------------------------


def test_taylor_polynomial_derivatives_at_the_centre():
    def fn(z):
        return jnp.stack([jnp.sin(z[0]) * jnp.exp(z[1] * z[2]), z[0] ** 3 / (1 + z[1] ** 2)])

    z0 = jnp.array([0.3, -0.5, 0.8])

    @jax.jit
    def derivatives(z0):
        poly = pushjax.taylor_polynomial(fn, z0, 2, scales=[1.0, 2.0, 0.5])
        out, a, b = [], fn, poly
        for _ in range(3):
            # At the centre δ = 0 exactly: where δ**α would give NaN derivatives.
            out.append((a(z0), b(z0)))
            a, b = jax.jacfwd(a), jax.jacfwd(b)
        return out, b(z0)

    out, third = derivatives(z0)
    for k, (exact, poly) in enumerate(out):
        assert np.all(np.isfinite(poly))
        # Round-off, allowed one more digit per derivative order k.
        np.testing.assert_allclose(poly, exact, rtol=1e-12, atol=1e-12 * 10**k)
    np.testing.assert_allclose(third, 0.0, atol=1e-12)  # degree 2: third derivative 0


def test_friction_taylor_polynomial_matches_nested_derivatives():
    # The localised systems replace support friction by this polynomial (degree
    # order - 1); its derivatives must be those of `contact_friction`.
    system = _system(mu=0.3)

    def friction(z):
        return jnp.stack(pushjax.contact_friction(system, None, z[0], z[1], z[2]))

    @jax.jit
    def compare(z0):
        poly = pushjax.taylor_polynomial(friction, z0, 2, scales=[2.0, 5.0, 5.0])
        # Second derivatives by central differences of the exact Jacobian (error
        # ~ h² D⁴F, h = 1e-4 relative).
        h = 1e-4 * jnp.maximum(jnp.abs(z0), 1.0)
        steps = jnp.diag(h)
        jac = jax.vmap(jax.jacfwd(friction))(jnp.concatenate([z0 + steps, z0 - steps]))
        fd2 = jnp.moveaxis((jac[:3] - jac[3:]) / (2 * h[:, None, None]), 0, -1)
        return (
            (friction(z0), poly(z0), 1e-12),
            (jax.jacfwd(friction)(z0), jax.jacfwd(poly)(z0), 1e-10),
            (fd2, jax.jacfwd(jax.jacfwd(poly))(z0), 1e-6),
        )

    for z0 in (jnp.array([0.6, 3.0, -1.4]), jnp.array([-0.05, 2.0, 4.0])):  # near, far field
        for exact, poly, tol in compare(z0):
            scale = float(jnp.abs(exact).max())
            np.testing.assert_allclose(poly, exact, rtol=tol, atol=tol * scale)
