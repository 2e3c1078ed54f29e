r"""Maximum-likelihood estimation of the push from every sample so far, with its uncertainty.

**Model.** The contact is frictionless (state $x = (s, u, \omega, v_T)$), rolling
($x = (s, u, \omega)$) or Coulomb (`"coulomb"`: finite contact friction $\mu_c$, the
4-state with its sliding and sticking modes and the switches between them, as
`pushjax.simulate` runs them; docs/model.md), and the finger motion is known. The
unknowns $\theta$ are the initial state in a chosen parametrisation and, optionally,
model and sensor parameters:

- `initial="rest"` (default): the push starts with the object at rest relative to the
  finger, $x_0 = (s_0, u_0, 0, v_{FT}(s_0))$, and $\theta \ni (s_0, u_0)$ (Jia and
  Erdmann, IJRR 1999: the initial pose from the first contacts). `"full"`: every
  component of $x_0$ is unknown.
- `fit` adds any of `"offset"` (the angle sensor's constant offset, degrees),
  `"support_mu"` (support friction μ), `"contact_mu"` (contact friction μ_c, Coulomb
  contact only), `"support_pressure"` (the share β of the weight on the vertices,
  `pushjax.support_friction`), `"force_offset"` (the force sensor's bridge offsets
  $b$, dyn), `"force_rotation"` (its mounting rotation δ, rad) and `"force_gain"` (its
  gains $k$).

**Likelihood.** Readings are independent and Gaussian. The contact-angle sensor
(`pushjax.AngleSensor`) gives $\tilde s_i = s(t_i;\theta) + r\varphi_{\text{off}} +
r\sigma\xi_i$; the force sensor (`pushjax.ForceSensor`), when `measurement` includes
`"force"`, gives raw readings $\tilde f_i = \operatorname{diag}(k)R(\delta)^\top
f(t_i;\theta) + b + \sigma_f\eta_i$ with $f$ the model's contact force on the finger.
The negative log-likelihood is, up to a constant, $\tfrac12\lVert r(\theta)\rVert^2$
with the whitened residuals $r_i = (\text{model}_i - \text{reading}_i)/\sigma$ of the
valid samples (invalid ones are 0, whatever their value). The model is one diffrax
solve from $t = 0$ (Tsit5, PID steps landing on the finger's acceleration jumps),
evaluated at the samples by its dense output; for Coulomb contact it is
`pushjax.simulate` sampled on the data's uniform grid, or with `forward="grid"`
`pushjax.simulate_grid`: fixed Runge–Kutta steps synchronous with the samples, the
contact mode chosen at each step's start (its program compiles several times faster;
its contact force is within a percent or two of a force sensor's noise of the
simulator's).

**Vibration.** With `force_vibration=κ` the force readings' error is not isotropic:
a real arm's readings swing in size with the force (vibration, stick–slip) while
their direction holds. The reading $\tilde f_i$ then has covariance
$\Sigma_i = \sigma_f^2 I + \kappa^2 g_i g_i^\top$, with $g_i$ the predicted reading
less the offset: $\sigma_f$ across $g_i$, $\sqrt{\sigma_f^2 + \kappa^2\lVert
g_i\rVert^2}$ along it (a multiplicative error of relative standard deviation κ plus
white noise). The residuals are the error's parts along and across $g_i$, each
whitened by its own standard deviation, and one more per sample,
$\sqrt{\log\det(\Sigma_i/\sigma_f^2)} = \sqrt{\log(1 + \kappa^2\lVert g_i
\rVert^2/\sigma_f^2)}$: with it $\lVert r\rVert^2$ is the Gaussian $-2\log$
likelihood of $\Sigma_i$ (up to a constant), whose variance depends on θ; without it
the fit would favour a larger force, of larger variance. Where $\kappa\lVert g_i
\rVert$ vanishes the error is whitened by $\sigma_f$ alone (double-`where`). The
robust loss applies to the two whitened parts. The Gauss–Newton information $J^\top J$
of these residuals holds the mean's information exactly and the variance's only
approximately ($\tfrac14(\partial\log v)^2(1 + 1/\log(v/\sigma_f^2))$ per reading
against Fisher's $\tfrac12(\partial\log v)^2$, $v$ the variance along $g_i$); the
force's direction, which carries most of what the readings say about the contact,
enters through the mean.

**Robust losses.** `loss="huber"` or `"cauchy"` replaces $\tfrac12 r_i^2$ by
$\rho(r_i)$ (Huber 1964: $r^2/2$ for $|r| \le k$, $k|r| - k^2/2$ beyond; Cauchy:
$\tfrac{k^2}2\log(1 + r^2/k^2)$), for readings with outliers (a force sensor's
stick–slip samples near zero). The solver sees the equivalent residuals
$\tilde r_i = \operatorname{sign}(r_i)\sqrt{2\rho(r_i)}$, so that
$\tfrac12\lVert\tilde r\rVert^2 = \sum\rho(r_i)$ and the same Gauss–Newton steps
apply (Triggs et al., "Bundle adjustment: a modern synthesis", 2000, §4.3, without
the second-order correction); the covariance is then $(\tilde J^\top\tilde J)^{-1}$,
the curvature of the robust cost, which down-weights the outliers it discounts.

**Solve.** Projected Levenberg–Marquardt (`pushjax._estimators._least_squares`) with
$J = \partial r/\partial\theta$ from `jax.jacfwd` through the solve
(`diffrax.ForwardMode`: forward sensitivities). Bounds are kept by projection: the
contact on the edge ($u_{lo} \le u_0 \le u_{hi}$), μ ≥ 0, gains ≥ 10⁻³, and for
`"full"` $|\omega_0| \le$ `omega_bound`, $|v_{T0} - v_{FT}| \le 2|v_F| + 1$ cm/s. The
likelihood has a second minimum across the fold (in frictionless contact at rest
$\dot\omega_0 = -uF_n/(u^2 + \rho^2)$ takes one value at $u$ and $\rho^2/u$), so a
*restart* evaluates the cost on `starts` values of $u_0$ evenly spaced on the edge
(vmapped, no derivatives; $s_0$ at the first reading, its error profiled out as a
constant shift of the readings; with force readings of Coulomb contact, also at $s_0$
shifted by $\pm r\arctan\mu_c$, the friction cone's edges), runs the steps from
the grid's two lowest local minima and from the previous solution, and keeps the most
likely.

**Mode switches and events.** Frictionless and rolling contact have one mode for the
whole horizon, so no event or switch lies inside the solve: the derivative is that of
a smooth ODE solution (diffrax's forward-mode differentiation of the Runge–Kutta
steps, with the step-size controller's decisions held fixed, the usual
discretise-then-differentiate convention). The finger's acceleration jumps are at
known times, which the steps land on; they do not depend on $\theta$. Coulomb contact
switches between sticking and sliding at events whose times depend on $\theta$:
`pushjax.simulate` locates them by a root find, which diffrax differentiates
implicitly, so $J$ includes the motion of the switch times; the mode sequence itself
is held fixed within one derivative (a switch that appears or vanishes is a kink of
the cost). With `forward="grid"` the mode of each step is held fixed, and $J$ leaves
out the motion of a switch time (a term of the order of one step's change of the
vector field; an end's motion is in it). Samples after the plant leaves the model
(contact off the edge, separation) must be marked invalid by the caller, as
`pushjax.plant_record` does; with Coulomb contact, samples after the simulated push
ends hold its final state.

**Uncertainty.** The Laplace approximation of the posterior (flat prior) at the
estimate is Gaussian with covariance $\Sigma = (J^\top J)^{-1}$ (the Gauss–Newton
Hessian of the whitened cost, which is the Fisher information evaluated at
$\hat\theta$). Standard errors of any derived quantity $g(\theta)$ (the state along
the trajectory, the world pose) follow by the delta method,
$\operatorname{var} g = \nabla g\,\Sigma\,\nabla g^\top$, with the state's
sensitivities from the same forward-mode pass. The Cramér–Rao bound of the same data
is the same formula at the true $\theta$ (`mle_information`).

**Online use** (`mle_estimate`). Updates every `update_interval` seconds use the
samples so far. With `online="refit"` (default) each is a few steps warm-started
from the previous solution (with its damping); restarts run at the first update, at
updates $2^k$, and at the last one. With `online="linearised"` the model is
linearised at θ_lin (one forward-mode solve) at updates $2^k - 1$ up to half the
data and at the last, and every update is the Gauss–Newton step from θ_lin on the
running sums $H_k = \sum_{i \le j_k} J_i^\top J_i$, $b_k = \sum_{i \le j_k}
J_i^\top r_i$ of the samples so far, $\hat\theta_k = \theta_\text{lin} - H_k^{-1}b_k$
(projected), with covariance $H_k^{-1}$ and states $x_\text{lin} +
S(\hat\theta_k - \theta_\text{lin})$; the first `LINEARISED_RESTARTS`
linearisations start from the lowest cost of the restart grid and the previous
estimate (the recursive Gauss–Newton of Bell, "The iterated Kalman smoother as a
Gauss–Newton method", SIAM J. Optim. 1994, re-linearised on a doubling schedule).
The estimate between two updates is the model run from the earlier update's
solution, so the estimate at $t$ uses only the samples up to $t$. Before the first
update it is the model run from the initial estimate. The updates are one
`lax.scan` of fixed shape: jit and vmap it over trials.

**Status.** `MLEStatus` flags: `AT_BOUND` (the estimate of $u_0$ sits on an end of
the edge, or that of $s_0$ on an end of `s0_bounds`: the interval there is one-sided), `ILL_CONDITIONED` ($J^\top J$ singular:
some unknown is not seen, its standard error is inf), `FAILED` (no finite fit). A
failed update keeps the previous solution; the outputs stay finite.

**Where the parts are**, in the order they build on each other:

- `_parameters`: constants, `MLEStatus`, `MLEData`, the unknowns θ and their system,
  the pushable edges;
- `_model`: the model of the readings, the residuals and the box of θ;
- `_fit`: the all-samples fit (`mle_fit`: restarts, steps, covariance, evidence) and
  the Fisher information (`mle_information`);
- `_online`: on-line use (`mle_estimate`: refits, linearised updates, the on-line
  edge bank);
- `_bank`: the unknown-edge bank (`mle_edge_bank`);
- `_estimator`: the settings, checked at construction (`MLEEstimator`).
"""

from ._bank import EdgeBank as EdgeBank
from ._bank import edge_bank as edge_bank
from ._bank import mle_edge_bank as mle_edge_bank
from ._estimator import MLEEstimator as MLEEstimator
from ._fit import MLEFit as MLEFit
from ._fit import mle_fit as mle_fit
from ._fit import mle_information as mle_information
from ._model import fitted_sensor as fitted_sensor
from ._model import predicted_readings as predicted_readings
from ._online import MLEDetails as MLEDetails
from ._online import mle_estimate as mle_estimate
from ._parameters import MLEData as MLEData
from ._parameters import MLEStatus as MLEStatus
from ._parameters import pushable_edges as pushable_edges

__all__ = [
    "EdgeBank",
    "MLEData",
    "MLEDetails",
    "MLEEstimator",
    "MLEFit",
    "MLEStatus",
    "edge_bank",
    "fitted_sensor",
    "mle_edge_bank",
    "mle_estimate",
    "mle_fit",
    "mle_information",
    "predicted_readings",
    "pushable_edges",
]
