"""The maximum-likelihood estimator's options for real recordings: Coulomb contact,
robust losses, a measurement of the force offsets, the vibration noise model, and
unit-free singularity tests.
Construction-time checks and closed forms, and one small fit (the support-pressure
share from exact force readings: one simulation and one `mle_fit` compiled); the
other fits, on recordings, run in test_estimate.py."""

import math

import jax.numpy as jnp
import numpy as np
import pytest

import pushjax
from pushjax._estimators._mle._fit import _covariance, _starts, _status
from pushjax._estimators._mle._model import _project, _vibrating
from pushjax._experiments._recorded_push import noise_and_vibration

SQUARE = [[-4.5, -4.5], [4.5, -4.5], [4.5, 4.5], [-4.5, 4.5]]


def _system(contact_mu=0.2):
    return pushjax.PushSystem(pushjax.Polygon(SQUARE), finger_radius=0.5, contact_mu=contact_mu)


PUSH = pushjax.Push([0.0, 5.0])


def test_contact_defaults_to_coulomb_for_finite_friction():
    assert pushjax.MLEEstimator(_system(0.2), PUSH).contact == "coulomb"
    assert pushjax.MLEEstimator(_system(0.2), PUSH).order == 4
    assert pushjax.MLEEstimator(_system(0.0), PUSH).contact == "frictionless"
    assert pushjax.MLEEstimator(_system(math.inf), PUSH).contact == "rolling"


@pytest.mark.parametrize(
    "system, options, expected",
    [
        (_system(math.inf), dict(contact="coulomb"), "finite contact friction"),
        (_system(0.2), dict(contact="sliding"), "mle.contact"),
        (_system(0.0), dict(fit=("contact_mu",)), "needs contact='coulomb'"),
        (_system(0.2), dict(loss="l1"), "mle.loss"),
        (_system(0.2), dict(loss="huber", loss_scale=0.0), "mle.loss_scale"),
        (_system(0.2), dict(loss_scale=2.0), "gaussian loss has no scale"),
        (_system(0.2), dict(forward="fixed"), "mle.forward: must be one of"),
        (_system(0.0), dict(forward="grid"), "'grid' is a forward model of Coulomb contact"),
        (_system(0.2), dict(offset_prior=([0, 0], [1, 1])), "needs 'force_offset'"),
        (
            _system(0.2),
            dict(measurement="force", fit=("force_offset",), offset_prior=([0, 0], [1, 0])),
            "std > 0",
        ),
        (
            _system(0.2),
            dict(measurement="force", fit=("force_offset",), offset_prior=[1, 2, 3]),
            "mle.offset_prior",
        ),
        (_system(0.2), dict(s0_bounds=(0.3, 0.3)), "mle.s0_bounds: must be"),
        (_system(0.2), dict(s0_bounds=(0.0, math.inf)), "mle.s0_bounds: must be"),
        (_system(0.2), dict(s0_bounds=[1.0]), "mle.s0_bounds: must be"),
        (_system(0.2), dict(force_vibration=0.2), "mle.force_vibration: needs force readings"),
        (_system(0.2), dict(measurement="force", force_vibration=-0.1), "must be a finite"),
        (_system(0.2), dict(measurement="force", force_vibration=math.nan), "must be a finite"),
        (_system(0.2), dict(measurement="force", force_vibration=[0.1, 0.2]), "must be a finite"),
    ],
)
def test_bad_options_are_named(system, options, expected):
    with pytest.raises(pushjax.InputError, match=expected):
        pushjax.MLEEstimator(system, PUSH, **options)


def test_s0_bounds_box_every_step_and_flag_a_fit_on_their_ends():
    """`s0_bounds`: the projection clips ŝ₀ into the box (and nothing else changes),
    the restart grid starts inside it, and `MLEStatus.AT_BOUND` is set exactly on its
    ends, with the edge's own bound on u₀ unchanged."""
    system = _system(0.2)
    est = pushjax.MLEEstimator(system, PUSH, s0_bounds=(-0.2, 0.1))
    free = pushjax.MLEEstimator(system, PUSH)
    u_mid = 0.5 * float(system.u_lo + system.u_hi)
    for s0, expected in [(-1.0, -0.2), (-0.2, -0.2), (0.05, 0.05), (0.7, 0.1)]:
        theta = jnp.array([s0, u_mid])
        np.testing.assert_array_equal(_project(est, theta), [expected, u_mid])
        np.testing.assert_array_equal(_project(free, theta), [s0, u_mid])
    flags = {
        s0: int(_status(est, jnp.array([s0, u_mid]), jnp.asarray(True), jnp.asarray(False)))
        for s0 in (-0.2, -0.1999, 0.0999, 0.1)
    }
    at = int(pushjax.MLEStatus.AT_BOUND)
    assert flags == {-0.2: at, -0.1999: 0, 0.0999: 0, 0.1: at}
    on_edge = _status(est, jnp.array([0.0, float(system.u_hi)]), jnp.asarray(True), False)
    assert int(on_edge) == at
    # The restart grid: s₀ from the first reading (1.0 cm, outside) clipped to 0.1.
    data = pushjax.MLEData(jnp.linspace(0, 0.1, 11), jnp.full(11, 1.0), jnp.ones(11, bool))
    starts = _starts(est, data, jnp.array([0.0, 0.0]))
    np.testing.assert_array_equal(starts[:-1, 0], 0.1)


def test_refit_online_updates_refuse_coulomb_contact():
    est = pushjax.MLEEstimator(_system(0.2), PUSH)
    data = pushjax.MLEData(jnp.linspace(0, 0.1, 11), jnp.zeros(11), jnp.ones(11, bool))
    with pytest.raises(pushjax.InputError, match="refit on-line updates.*online='linearised'"):
        pushjax.mle_estimate(est, data, jnp.zeros(4))


def test_parameter_names_and_nominal_values():
    system = pushjax.PushSystem(
        pushjax.Polygon(SQUARE), finger_radius=0.5, support_mu=0.3, contact_mu=0.2,
        support_pressure=0.25,
    )  # fmt: skip
    est = pushjax.MLEEstimator(
        system, PUSH, fit=("support_pressure", "contact_mu", "support_mu"), measurement="both"
    )
    # Canonical order, whatever the spelling.
    assert est.parameter_names() == ("s0", "u0", "support_mu", "contact_mu", "support_pressure")
    from pushjax._estimators._mle._model import _project
    from pushjax._estimators._mle._parameters import initial_theta

    theta = initial_theta(est, jnp.array([0.7, 1.0, 0.0, 0.0]))
    np.testing.assert_allclose(np.asarray(theta), [0.7, 1.0, 0.3, 0.2, 0.25])
    # The projection keeps μ, μ_c ≥ 0 and β in [0, 1].
    projected = np.asarray(_project(est, jnp.array([0.7, 1.0, -0.1, -0.2, 1.5])))
    np.testing.assert_allclose(projected, [0.7, 1.0, 0.0, 0.0, 1.0])


def test_covariance_does_not_depend_on_units():
    """Σ = (JᵀJ)⁻¹ (numpy.linalg.inv written out) for a Jacobian whose columns differ by
    10⁹ in scale (dyn against cm): not called singular, and the inverse is right."""
    rng = np.random.default_rng(0)
    J = rng.standard_normal((200, 4)) * np.array([40.0, 20.0, 160.0, 2e-4])
    cov, singular = _covariance(jnp.asarray(J))
    assert not bool(singular)
    np.testing.assert_allclose(np.asarray(cov), np.linalg.inv(J.T @ J), rtol=1e-9)
    # A column the data do not see is singular: inf everywhere.
    J0 = J.copy()
    J0[:, 3] = 0.0
    cov0, singular0 = _covariance(jnp.asarray(J0))
    assert bool(singular0) and np.all(np.isinf(np.asarray(cov0)))
    # Two proportional columns too, whatever their scale.
    J1 = J.copy()
    J1[:, 3] = 1e-6 * J1[:, 0]
    assert bool(_covariance(jnp.asarray(J1))[1])


def test_support_pressure_is_recovered_from_exact_force_readings():
    """Exact force readings of a frictionless push with β = 0.5 give back β (and u₀,
    s₀) to 1e-6, the model's β = 0 guess notwithstanding: the estimator fits the
    support-pressure share through `jax.jacfwd` of the friction law."""
    import jax

    def system(beta):
        return pushjax.PushSystem(
            pushjax.Polygon(SQUARE), finger_radius=0.5, support_mu=0.3, contact_mu=0.0,
            support_pressure=beta, mass=500.0,
        )  # fmt: skip

    push = pushjax.Push([0.0, 8.0], position=(0.0, -5.0))
    truth = system(0.5)
    x0 = pushjax.initial_state(truth, push, contact=2.0, normal_angle=math.pi / 2)
    traj = pushjax.simulate(truth, push, x0, 0.8, num_samples=201)
    assert int(traj.outcome) == 0
    force = jax.vmap(lambda s, fn, ft: pushjax.finger_force(truth, s, fn, ft))(
        traj.s, traj.f_n, traj.f_t
    )
    data = pushjax.MLEData(traj.t, traj.s, jnp.ones(201, bool), force)
    est = pushjax.MLEEstimator(
        system(0.0), push, measurement="force", fit=("support_pressure",), sample_rate=250.0,
        force_noise=100.0, starts=6,
    )  # fmt: skip
    fit = jax.jit(pushjax.mle_fit)(est, data, jnp.asarray(x0))
    theta = np.asarray(fit.theta)
    np.testing.assert_allclose(theta, [float(x0[0]), 2.0, 0.5], atol=1e-6)
    assert int(fit.status) == 0 and np.all(np.isfinite(np.asarray(fit.theta_std)))


def _vibration_nll(error, force, sigma, kappa):
    """-2 log-likelihood (less its constant) of force errors under the covariance
    Σ = σ² I + κ² g gᵀ of `MLEEstimator(force_vibration=κ)`, by NumPy's linear
    algebra: Σ eᵀ Σ⁻¹ e + log det(Σ / σ²)."""
    total = 0.0
    for e, g in zip(error, force, strict=True):
        cov = sigma**2 * np.eye(2) + kappa**2 * np.outer(g, g)
        total += e @ np.linalg.solve(cov, e) + np.linalg.slogdet(cov / sigma**2)[1]
    return total


def _vibration_terms(error, force, sigma, kappa, offset=(0.0, 0.0)):
    est = type("Est", (), {"force_noise": jnp.asarray(sigma), "force_vibration": kappa})
    sensor = pushjax.ForceSensor(offset=offset)
    predicted = jnp.asarray(force) + jnp.asarray(offset)
    return _vibrating(est, sensor, predicted, jnp.asarray(error))


def test_vibration_residuals_are_the_gaussian_likelihood_of_their_covariance():
    """The whitened residuals and scale terms of the vibration model sum to the
    Gaussian likelihood of Σ = σ² I + κ² g gᵀ, computed independently; κ = 0 and a
    zero force give the isotropic residuals e/σ exactly."""
    rng = np.random.default_rng(3)
    force = rng.normal(0.0, 3e5, (40, 2))
    force[5] = 0.0  # no predicted force: isotropic
    error = rng.normal(0.0, 2e4, (40, 2))
    sigma, kappa, offset = 1.5e4, 0.4, (3e4, -2e4)
    whitened, scale = _vibration_terms(error, force, sigma, jnp.asarray(kappa), offset)
    total = float(jnp.sum(whitened**2) + jnp.sum(scale**2))
    assert total == pytest.approx(_vibration_nll(error, force, sigma, kappa), rel=1e-12)
    np.testing.assert_allclose(whitened[5], error[5] / sigma, rtol=0, atol=1e-15)
    assert float(scale[5]) == 0.0
    # The part across the force is whitened by σ alone, whatever κ.
    d = force[0] / np.linalg.norm(force[0])
    across = (error[0, 1] * d[0] - error[0, 0] * d[1]) / sigma
    assert float(whitened[0, 1]) == pytest.approx(across, rel=1e-12)
    iso, scale0 = _vibration_terms(error, force, sigma, jnp.asarray(0.0))
    np.testing.assert_allclose(np.sum(np.asarray(iso) ** 2, 1), np.sum((error / sigma) ** 2, 1),
                               rtol=1e-12)  # fmt: skip
    assert not np.any(np.asarray(scale0))


@pytest.mark.parametrize("kappa, force", [(0.0, (2e5, 1e5)), (0.3, (0.0, 0.0)), (0.3, (2e5, 1e5))])
def test_vibration_cost_has_finite_gradients_at_its_edges(kappa, force):
    """The cost's gradient in the force and κ is finite at κ = 0 and at a zero force
    (the double-`where`), and away from them matches central differences."""
    import jax

    error = jnp.asarray([[1.2e4, -0.7e4]])

    def cost(g, k):
        w, scale = _vibration_terms(error, g[None], 1e4, k)
        return jnp.sum(w**2) + jnp.sum(scale**2)

    g = jnp.asarray(force, float)
    dg, dk = jax.grad(cost, argnums=(0, 1))(g, jnp.asarray(kappa))
    assert np.all(np.isfinite(dg)) and np.isfinite(dk)
    if kappa > 0 and np.any(np.asarray(force)):
        h = 1e-6 * float(jnp.linalg.norm(g))
        fd = [
            (cost(g.at[i].add(h), kappa) - cost(g.at[i].add(-h), kappa)) / (2 * h) for i in (0, 1)
        ]
        np.testing.assert_allclose(dg, fd, rtol=1e-6)
        hk = 1e-6
        fdk = (cost(g, kappa + hk) - cost(g, kappa - hk)) / (2 * hk)
        assert float(dk) == pytest.approx(float(fdk), rel=1e-6)


def test_noise_and_vibration_recover_sigma_and_kappa():
    """σ_f from the parts across the force and κ by maximum likelihood along it, on
    errors drawn from the model (M = 4000). Their sampling errors: the MAD's relative
    standard error is 1.17/√M ≈ 0.018 (its asymptotic variance 1.36 σ²/M), κ's
    1/√(2M) · (1 + σ²/(κ²g²)) ≈ 0.012 relative (the Fisher information 2/κ² per
    reading when κg ≫ σ); 5 of them bound each."""
    rng = np.random.default_rng(7)
    M, sigma, kappa = 4000, 1.5e4, 0.45
    angle = rng.uniform(-np.pi, np.pi, M)
    g = rng.uniform(1e5, 3e5, M)[:, None] * np.stack([np.cos(angle), np.sin(angle)], 1)
    d = g / np.linalg.norm(g, axis=1, keepdims=True)
    along = rng.normal(0.0, 1.0, M) * np.sqrt(sigma**2 + kappa**2 * np.sum(g * g, 1))
    across = rng.normal(0.0, sigma, M)
    error = along[:, None] * d + across[:, None] * np.stack([-d[:, 1], d[:, 0]], 1)
    s_hat, k_hat = noise_and_vibration(error, g)
    assert abs(s_hat / sigma - 1) < 5 * 0.018, s_hat
    assert abs(k_hat / kappa - 1) < 5 * 0.012 + 0.005 / kappa, k_hat  # the grid's step
    # Without vibration κ comes out at (nearly) zero: κ̂² has a sampling error of about
    # √2 σ²/(g²√M) ≤ 5e-4 (g ≥ 1e5), so 5 of them keep κ̂ ≤ 0.05.
    s0, k0 = noise_and_vibration(rng.normal(0.0, sigma, (M, 2)), g)
    assert abs(s0 / sigma - 1) < 5 * 0.018 and k0 <= 0.05, (s0, k0)
