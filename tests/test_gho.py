"""The GHO observer's map, Jacobian, correction and guard, against independent references.

- Φ and ∂Φ/∂x against SymPy (support friction off, so the fields are closed-form), for
  both variants and both ways of treating the finger acceleration inside Φ.
- With support friction on, against nested `jax.jacfwd` through the exact friction
  (the observer differentiates a Taylor model of it instead).
- The correction solves ∂Φ/∂x δ = S∞⁻¹Cᵀ e; the damped inverse equals the plain one away
  from the singular set; the 2×2 σ_min guard is exact at its edge cases.
"""

import math

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import sympy as sp

import pushjax
from pushjax import PAPER_HEPTAGON
from pushjax._estimators._gho import _sigma_min_2x2

PUSH = pushjax.Push([0.3, 5.0], [[0.5, 1.0, 10.0]])
T_EVAL = 0.2  # inside the acceleration segment: v_F = (0.5, 7), a_F = (1, 10)


def _system(contact, support_mu):
    mu_c = 0.0 if contact == "frictionless" else math.inf
    return pushjax.PushSystem(
        PAPER_HEPTAGON, edge=0, finger_radius=1.3, support_mu=support_mu, contact_mu=mu_c
    )


def _sympy_map(contact, system, v_F, a_F):
    """Φ and ∂Φ/∂x of docs/model.md's fields without support friction, by SymPy."""
    r, d, rho = (float(system.finger_radius), float(system.d), float(system.rho))
    s, u, w, vt = sp.symbols("s u w v_T")
    phi = s / r
    n = sp.Matrix([sp.cos(phi), sp.sin(phi)])
    t = sp.Matrix([-sp.sin(phi), sp.cos(phi)])
    vf, af = sp.Matrix(v_F), sp.Matrix(a_F)
    v_ft, v_fn = (vf.T * t)[0], (vf.T * n)[0]
    a_ft, a_fn = (af.T * t)[0], (af.T * n)[0]
    if contact == "frictionless":
        x = [s, u, w, vt]
        k = a_fn - 2 * w * (vt - v_ft) + (r + d) * w**2
        field = [r * w, vt - v_ft - (r + d) * w, u * k / (u**2 + rho**2), w * (u * w - v_fn)]
    else:
        x = [s, u, w]
        w_dot = (u * a_fn - d * a_ft + r * u * w**2) / (u**2 + d**2 + rho**2)
        field = [r * w, -r * w, w_dot]
    terms = [s]
    for _ in range(len(x) - 1):
        g = terms[-1]
        terms.append(sum(sp.diff(g, xi) * fi for xi, fi in zip(x, field, strict=True)))
    jac = sp.Matrix(terms).jacobian(x)
    return sp.lambdify([x], terms, "numpy"), sp.lambdify([x], jac, "numpy")


@pytest.mark.parametrize("contact", ["frictionless", "rolling"])
@pytest.mark.parametrize("map_inputs", ["drift", "current"])
def test_map_and_jacobian_match_sympy(contact, map_inputs):
    system = _system(contact, 0.0)
    obs = pushjax.GHOObserver(system, PUSH, 10.0, map_inputs=map_inputs)
    _, v_F, a_F = pushjax.finger_motion(PUSH, T_EVAL)
    a_map = np.asarray(a_F) if map_inputs == "current" else np.zeros(2)
    phi_ref, jac_ref = _sympy_map(contact, system, np.asarray(v_F), a_map)
    f = jax.jit(lambda x: pushjax.observer_map_jacobian(obs, T_EVAL, x))
    rng = np.random.default_rng(0)
    for _ in range(5):
        x = np.array([1.3 * math.pi / 2 + 0.3, 0.0, 0.0, 0.0])[: obs.order]
        x = x + rng.normal(scale=[0.2, 1.0, 0.5, 1.0][: obs.order])
        phi, jac = f(jnp.asarray(x))
        # Round-off: the entries are O(1-10) here and agree to ~3e-14.
        np.testing.assert_allclose(phi, np.array(phi_ref(list(x)), float), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(jac, np.array(jac_ref(list(x)), float), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("contact", ["frictionless", "rolling"])
def test_jacobian_with_friction_matches_nested_autodiff(contact):
    # The observer differentiates a second-order Taylor model of support friction; the
    # reference differentiates the exact friction (lie_derivatives + jacfwd).
    system = _system(contact, 0.3)
    obs = pushjax.GHOObserver(system, PUSH, 10.0, map_inputs="current")
    _, v_F, a_F = pushjax.finger_motion(PUSH, T_EVAL)
    if contact == "frictionless":

        def field(y):
            return pushjax.frictionless_vector_field(system, y, v_F, a_F)[0]
    else:

        def field(y):
            return pushjax.rolling_vector_field(system, y, v_F, a_F)[0]

    phi = pushjax.lie_derivatives(lambda y: y[0], field, obs.order - 1)
    x = jnp.array([1.3 * math.pi / 2 + 0.1, 0.6, 0.4, -0.3][: obs.order])
    ref = jax.jit(lambda x: (phi(x), jax.jacfwd(phi)(x)))(x)
    got = jax.jit(lambda x: pushjax.observer_map_jacobian(obs, T_EVAL, x))(x)
    for g, r in zip(got, ref, strict=True):
        scale = 1.0 + np.max(np.abs(np.asarray(r)))
        # ∂Φ/∂x carries the friction jet's Hessian, which matches nested autodiff to
        # ~5e-12 relative in the near field (tests/test_friction_jet.py).
        np.testing.assert_allclose(g, r, rtol=1e-10, atol=1e-11 * scale)


def test_first_two_rows_are_exact():
    # Φ₁ = s and Φ₂ = r ω in every mode: the solve relies on it.
    obs = pushjax.GHOObserver(_system("frictionless", 0.3), PUSH, 10.0)
    _, jac = jax.jit(lambda x: pushjax.observer_map_jacobian(obs, T_EVAL, x))(
        jnp.array([2.0, 0.3, 0.2, 0.1])
    )
    r = float(obs.system.finger_radius)
    np.testing.assert_array_equal(np.asarray(jac[:2]), [[1, 0, 0, 0], [0, 0, r, 0]])


@pytest.fixture(scope="module")
def corrections():
    obs = {
        inv: pushjax.GHOObserver(_system("frictionless", 0.3), PUSH, 7.0, inverse=inv)
        for inv in ("plain", "damped")
    }

    @jax.jit
    def run(x, e):
        jac = pushjax.observer_map_jacobian(obs["plain"], T_EVAL, x)[1]
        plain = pushjax.gho_correction(obs["plain"], T_EVAL, x, e)
        damped = pushjax.gho_correction(obs["damped"], T_EVAL, x, e)
        return jac, plain, damped

    return obs, run


def test_correction_solves_the_linear_system(corrections):
    obs, run = corrections
    x = jnp.array([1.3 * math.pi / 2, 0.4, 0.2, 0.1])
    jac, plain, damped = run(x, 0.01)
    rhs = np.asarray(obs["plain"].gain) * 0.01
    assert float(plain.sigma) > 0.05  # a healthy point: the damping is off
    # The guarded inverse is exact to (μ_g/σ)² < 1e-13, plus the solve's round-off.
    np.testing.assert_allclose(np.asarray(jac) @ np.asarray(plain.delta), rhs, rtol=1e-10)
    # σ > ε: the damped solve is the plain one (the same arithmetic, but for round-off).
    np.testing.assert_allclose(damped.delta, plain.delta, rtol=1e-12)


def test_damped_inverse_is_bounded_near_the_singular_set(corrections):
    # Walk u through the fold of ∂Φ/∂x near u = -ρ at rest; the plain correction blows
    # up like 1/σ, the damped one stays below |b̂|/(2 μ₀) in the scaled coordinates.
    obs, run = corrections
    r = 1.3
    sigmas, plain_sizes, damped_sizes = [], [], []
    for u in np.linspace(-2.8, -1.9, 181):
        _, plain, damped = run(jnp.array([r * math.pi / 2, u, 0.0, 0.0]), 1e-3)
        sigmas.append(float(plain.sigma))
        plain_sizes.append(float(np.max(np.abs(np.asarray(plain.delta)))))
        damped_sizes.append(float(np.max(np.abs(np.asarray(damped.delta)))))
        assert np.all(np.isfinite(np.asarray(plain.delta)))
    k = int(np.argmin(sigmas))
    assert sigmas[k] < 1e-2
    assert plain_sizes[k] > 10 * damped_sizes[k]
    assert max(damped_sizes) < 50 * min(damped_sizes)


def test_sigma_min_2x2_matches_svd():
    rng = np.random.default_rng(1)
    f = jax.jit(_sigma_min_2x2)
    for _ in range(20):
        b = rng.normal(size=(2, 2))
        # Round-off of the closed form (|det|/σ_max) against LAPACK's SVD.
        np.testing.assert_allclose(f(jnp.asarray(b)), np.linalg.svd(b)[1][-1], rtol=1e-12)


@pytest.mark.parametrize(
    "b, expected",
    [
        (np.eye(2) * 0.7, 0.7),  # equal singular values: the discriminant is exactly 0
        (np.array([[0.0, 0.6], [-0.6, 0.0]]), 0.6),  # a scaled rotation: also 0
        (np.zeros((2, 2)), 0.0),  # B̂ = 0: σ_max = 0
        (np.array([[1.0, 2.0], [2.0, 4.0]]), 0.0),  # rank one: det = 0
    ],
)
def test_sigma_min_2x2_edge_cases_have_finite_gradients(b, expected):
    value, grad = jax.value_and_grad(_sigma_min_2x2)(jnp.asarray(b))
    assert float(value) == pytest.approx(expected, abs=1e-15)
    assert np.all(np.isfinite(np.asarray(grad)))


def test_sigma_min_2x2_gradient_matches_finite_differences():
    b = np.array([[0.8, -0.3], [0.2, 0.5]])
    g = np.asarray(jax.grad(_sigma_min_2x2)(jnp.asarray(b)))
    eps = 1e-6
    for i in range(2):
        for j in range(2):
            db = np.zeros((2, 2))
            db[i, j] = eps
            fd = (np.linalg.svd(b + db)[1][-1] - np.linalg.svd(b - db)[1][-1]) / (2 * eps)
            # Central differences, h = 1e-6: round-off ε/h ~ 2e-10, truncation h² ~ 1e-12.
            assert g[i, j] == pytest.approx(fd, rel=1e-6, abs=1e-9)


def test_zero_lambda_gives_zero_correction():
    obs = pushjax.GHOObserver(_system("rolling", 0.3), PUSH, 0.0)
    corr = jax.jit(lambda x: pushjax.gho_correction(obs, T_EVAL, x, 0.5))(
        jnp.array([2.0, 0.3, 0.2])
    )
    assert np.all(np.asarray(corr.delta) == 0.0)


def test_gho_step_traces_once_for_any_measurement(monkeypatch):
    """Un-jitted `gho_step` calls with new measurements reuse one compiled solve.

    The measurement reaches the vector field as diffrax `args`, not through a closure
    (which would make a new static term, and a recompile, per sample). Counted with
    `eqx.debug.assert_max_traces` on the observer's field: it runs only while diffrax
    traces, so its count must not grow after the first step.
    """
    from pushjax._estimators import _gho

    field = eqx.debug.assert_max_traces(_gho.gho_vector_field, max_traces=None)
    monkeypatch.setattr(_gho, "gho_vector_field", field)
    obs = pushjax.GHOObserver(_system("frictionless", 0.3), PUSH, 5.0)
    state = pushjax.gho_init(obs, jnp.array([1.3 * math.pi / 2, 0.5, 0.0, 0.0]))
    # A max_steps no other test uses: the first step must compile here, not hit a cache.
    steps = [pushjax.gho_step(obs, state, 2.05, 5e-4, max_steps=4093)]
    traced = eqx.debug.get_num_traces(field)
    assert traced > 0
    for s_measured in (2.06, jnp.asarray(2.07), 2.08):
        steps.append(pushjax.gho_step(obs, steps[-1], s_measured, 5e-4, max_steps=4093))
    assert eqx.debug.get_num_traces(field) == traced
    # The measurement does reach the field: a different sample, a different estimate.
    other = pushjax.gho_step(obs, state, 2.5, 5e-4, max_steps=4093)
    assert not np.allclose(other.estimate, steps[0].estimate)
    assert eqx.debug.get_num_traces(field) == traced
    assert all(int(step.status) & int(pushjax.GHOStatus.FAILED) == 0 for step in steps)


def test_gho_step_lands_on_the_acceleration_jump():
    """Across a jump of a_F, gho_step's clipped adaptive solve equals two solves that
    stop and restart at the jump exactly (no Runge–Kutta stage straddles it)."""
    obs = pushjax.GHOObserver(_system("frictionless", 0.3), PUSH, 5.0)
    jump = float(PUSH.durations[0])  # 0.5 s: a_F goes from (1, 10) to 0
    x0 = jnp.array([1.3 * math.pi / 2 + 0.2, 0.5, 0.3, 0.1])
    state = pushjax.gho_init(obs, x0, time=jump - 0.01)
    step = jax.jit(lambda st: pushjax.gho_step(obs, st, 2.2, 0.02, rtol=1e-12, atol=1e-12))
    got = step(state).estimate

    def field(t, y, args):
        return pushjax.gho_vector_field(obs, t, y, 2.2)[0]

    def solve(t0, t1, y0):
        return diffrax.diffeqsolve(
            diffrax.ODETerm(field),
            diffrax.Dopri8(),
            t0,
            t1,
            None,
            y0,
            stepsize_controller=diffrax.PIDController(rtol=1e-13, atol=1e-13),
            max_steps=10_000,
        ).ys[-1]

    reference = jax.jit(lambda y: solve(jump, jump + 0.01, solve(jump - 0.01, jump, y)))(x0)
    # Both solves at ~1e-12 local tolerance over 0.02 s; states are O(1).
    np.testing.assert_allclose(got, reference, rtol=1e-9, atol=1e-10)


def test_observer_validation():
    system = _system("frictionless", 0.3)
    with pytest.raises(ValueError, match="observer.lambda"):
        pushjax.GHOObserver(system, PUSH, -1.0)
    with pytest.raises(ValueError, match="observer.inverse"):
        pushjax.GHOObserver(system, PUSH, 1.0, inverse="pinv")
    sliding = pushjax.PushSystem(PAPER_HEPTAGON, edge=0, contact_mu=0.3)
    with pytest.raises(ValueError, match="known mode"):
        pushjax.GHOObserver(sliding, PUSH, 1.0)


def test_status_labels():
    flags = pushjax.GHOStatus.NEAR_SINGULAR | pushjax.GHOStatus.SINGULAR
    assert flags.label == "near_singular|singular"
    assert pushjax.GHOStatus(0).label == "ok"
