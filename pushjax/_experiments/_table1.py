"""The paper's Table 1: its rows, its object and push, random trials, and the table.

Jia and Erdmann (1998, Section 6) ran 30 random pushes per row: a 1 cm disk at 5 cm/s
north, accelerating at a_F north for the first 0.5 s, pushing a 7-gon on edge 0 with
support friction 0.3, in frictionless or rolling contact, observed by the GHO observer
with rate λ from an initial estimate û₀; u₀ and û₀ uniform on the edge. Successes are
trials whose estimate converged (|û - u| < 0.05 cm to the 1.5 s horizon).

The 7-gon is `pushjax.TABLE1_HEPTAGON` (a seeded search, `pushjax.search_table1_polygon`)
unless another object is given (`base`: `PAPER_HEPTAGON`, or a user's scenario).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from concurrent import futures as concurrent_futures

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._errors import InputError
from .._estimators._base import AbstractEstimator
from .._estimators._ekf import EKFEstimator
from .._estimators._mle import MLEEstimator
from .._estimators._newton import NewtonEstimator
from .._model._paper import TABLE1_HEPTAGON
from .._model._push import Push
from .._model._system import PushSystem
from ._batch import run_trials
from ._scoring import row_summary
from ._trials import Trial, TrialConfig, TrialResult, make_trials

__all__ = [
    "PAPER_TABLE1",
    "TABLE1_ESTIMATORS",
    "Table1Row",
    "table1",
    "table1_config",
    "table1_system",
    "table1_trials",
]


@dataclasses.dataclass(frozen=True)
class Table1Row:
    """One row of the paper's Table 1 and the paper's result for it.

    - `contact`: `"frictionless"` or `"rolling"`.
    - `a_F`: the finger's acceleration north for the first 0.5 s, cm/s².
    - `lam`: the GHO observer's rate λ, 1/s.
    - `paper_successes`, `paper_tests`: converged trials out of tests in the paper.
    - `paper_mean_time`: the paper's mean convergence time, s.
    """

    contact: str  # "frictionless" or "rolling"
    a_F: float  # finger acceleration, cm/s², north, for the first 0.5 s
    lam: float  # GHO λ
    paper_successes: int
    paper_mean_time: float  # s
    paper_tests: int = 30


#: The paper's Table 1 (Jia and Erdmann 1998, Section 6).
PAPER_TABLE1 = (
    Table1Row("frictionless", 0.0, 10.0, 29, 0.37),
    Table1Row("frictionless", 10.0, 10.0, 26, 0.41),
    Table1Row("rolling", 0.0, 10.0, 27, 0.22),
    Table1Row("rolling", 0.0, 5.0, 25, 0.56),
    Table1Row("rolling", 10.0, 10.0, 26, 0.25),
    Table1Row("rolling", 10.0, 5.0, 23, 0.57),
)

#: Table 1's push: the disk starts at 5 cm/s north and accelerates north for 0.5 s.
TABLE1_VELOCITY = (0.0, 5.0)
TABLE1_ACCELERATION_TIME = 0.5
#: u₀ and û₀ are drawn uniformly on the edge shrunk by this margin at each end (cm): on
#: a 6 cm edge the initial error is then at most 4.5 cm, the paper's.
TABLE1_MARGIN = 0.75


def table1_system(contact: str, base: PushSystem | None = None) -> PushSystem:
    """Table 1's system of one contact type: contact friction 0 (`"frictionless"`) or
    inf (`"rolling"`, rolling only).

    `base` gives the object, contact edge, finger and support friction (default:
    `TABLE1_HEPTAGON` pushed on edge 0 by a 1 cm disk, support friction 0.3); its
    contact edge must be longer than twice `TABLE1_MARGIN`.
    """
    if contact not in ("frictionless", "rolling"):
        raise InputError(f"contact: must be 'frictionless' or 'rolling', got {contact!r}")
    mu_c = 0.0 if contact == "frictionless" else math.inf
    if base is None:
        return PushSystem(
            TABLE1_HEPTAGON, edge=0, finger_radius=1.0, support_mu=0.3, contact_mu=mu_c
        )
    length = float(base.u_hi - base.u_lo)
    if not length > 2 * TABLE1_MARGIN:
        raise InputError(
            f"object.contact_edge: edge {int(base.edge)} is {length:.3g} cm long; Table 1 "
            f"draws u0 on it shrunk by {TABLE1_MARGIN} cm at each end, so it must be longer "
            f"than {2 * TABLE1_MARGIN} cm"
        )
    return eqx.tree_at(lambda s: s.contact_mu, base, jnp.asarray(mu_c))


def table1_config(contact: str, base: PushSystem | None = None, **options) -> TrialConfig:
    """The `TrialConfig` of Table 1's rows of one contact type.

    `contact` is `"frictionless"` or `"rolling"`, `base` the object (`table1_system`);
    `options` are `TrialConfig`'s keyword arguments (e.g. `inverse="damped"`,
    `sensor`, `rtol`).
    """
    return TrialConfig(table1_system(contact, base), contact=contact, **options)


def _newton(config: TrialConfig) -> AbstractEstimator:
    rate = float(config.sensor.rate) if config.sensor is not None else 2000.0
    return NewtonEstimator(
        config.system, Push([0.0, 0.0]), sample_rate=rate, contact=config.contact
    )


def _nominal_noise(config: TrialConfig) -> float:
    """The sensor's σ (degrees), or the paper's 0.5° for exact readings, whose
    likelihood or filter still needs a nominal one."""
    noise = float(config.sensor.noise) if config.sensor is not None else 0.0
    return noise if noise > 0 else 0.5


def _ekf(config: TrialConfig) -> AbstractEstimator:
    return EKFEstimator(
        config.system, Push([0.0, 0.0]), noise=_nominal_noise(config), contact=config.contact
    )


def _mle(config: TrialConfig, edges=None) -> AbstractEstimator:
    rate = float(config.sensor.rate) if config.sensor is not None else 2000.0
    return MLEEstimator(
        config.system,
        Push([0.0, 0.0]),
        edges=edges,
        noise=_nominal_noise(config),
        sample_rate=rate,
        contact=config.contact,
    )


#: The estimators `table1` runs by name: each maps the row's GHO `TrialConfig` (the
#: default estimator, with the requested inverse) to the estimator to run on the same
#: trials. Add an entry to run another estimator by name.
TABLE1_ESTIMATORS: dict[str, Callable[[TrialConfig], AbstractEstimator]] = {
    "gho": lambda config: config.estimator,
    "newton": _newton,
    "mle": _mle,
    "ekf": _ekf,
}


def table1_trials(config: TrialConfig, row: Table1Row, num_trials: int, key) -> Trial:
    """`num_trials` random trials of `row`, drawn from the PRNG `key`, for `config`.

    u₀ and û₀ (cm) are independent and uniform on the contact edge shrunk by
    `TABLE1_MARGIN` at each end; the push is Table 1's (`TABLE1_VELOCITY`, then
    `row.a_F` north for `TABLE1_ACCELERATION_TIME`); λ is `row.lam`; each trial gets its
    own sensor-noise key. Returns a batched `Trial` (`make_trials`).
    """
    sys = config.system
    k_u, k_hat, k_noise = jax.random.split(key, 3)
    lo, hi = sys.u_lo + TABLE1_MARGIN, sys.u_hi - TABLE1_MARGIN
    u0 = jax.random.uniform(k_u, (num_trials,), minval=lo, maxval=hi)
    u_hat0 = jax.random.uniform(k_hat, (num_trials,), minval=lo, maxval=hi)
    keys = jax.random.key_data(jax.random.split(k_noise, num_trials))
    push = Push(TABLE1_VELOCITY, [[TABLE1_ACCELERATION_TIME, 0.0, row.a_F]])
    pushes = jax.tree.map(lambda a: np.broadcast_to(a, (num_trials, *a.shape)), push)
    return make_trials(config, pushes, u0, u_hat0, row.lam, keys)


def table1(
    num_trials: int = 30,
    seed: int = 0,
    *,
    estimators=("gho",),
    inverses=("plain",),
    rows=PAPER_TABLE1,
    contacts=("frictionless", "rolling"),
    progress: Callable[[str, int, int], None] | None = None,
    block: int | None = None,
    base: PushSystem | None = None,
    edge: str = "known",
    concurrent: int | None = None,
    **options,
) -> tuple[list[dict], dict[tuple, TrialResult]]:
    """Run Table 1: every row × estimator × inverse on the same trials per row.

    **Arguments**

    - `num_trials`: trials per row (the paper's 30); `seed`: the PRNG seed.
    - `estimators`: names in `TABLE1_ESTIMATORS` (`"gho"`, `"newton"`, `"mle"`, `"ekf"`).
    - `inverses`: the GHO inverses to run (`"plain"`, `"damped"`); other estimators
      run once.
    - `rows`: the `Table1Row`s (default `PAPER_TABLE1`); `contacts` selects them by
      contact type.
    - `progress(label, done, total)`: called after each block of trials.
    - `block`: trials run together per device and call (`run_trials`).
    - `base`: the object, contact edge, finger and support friction (`table1_system`;
      default `TABLE1_HEPTAGON`).
    - `edge`: `"known"` (default) or `"auto"`: the MLE hypothesises every pushable
      edge (`MLEEstimator(edges="auto")`), and the rows add `edge_accuracy`, the
      fraction of trials whose final edge is the true one. Only `"mle"` can.
    - `concurrent`: how many batches run at once, each from its own thread (default:
      2 in a single process, where one batch's compile, which releases Python's lock,
      overlaps the next one's tracing (`run_trials` traces one batch at a time) and
      the other's compile; always 1 with several processes, which must meet in their
      collectives in the same order).
    - `options`: `TrialConfig`'s keyword arguments (e.g. `rtol`, `sensor`).

    Trials of the same contact type (and estimator and inverse) run as one batch
    (`run_trials`); each batch's results are the same however many run at once. Row
    `i`'s trials come from `fold_in(PRNGKey(seed), i)`, so every estimator and inverse
    sees the same u₀, û₀ and noise.

    **Returns** `(records, raw)`: the row records (`row_summary` plus the row's
    settings and the paper's numbers), sorted by row, and the raw `TrialResult`s by
    `(row index, estimator, inverse)`.
    """
    root = jax.random.PRNGKey(seed)
    records, raw = [], {}
    unknown = [e for e in estimators if e not in TABLE1_ESTIMATORS]
    if unknown:
        raise InputError(f"estimators: {unknown} are not among {sorted(TABLE1_ESTIMATORS)}")
    if edge not in ("known", "auto"):
        raise InputError(f"edge: must be 'known' or 'auto', got {edge!r}")
    if edge == "auto" and set(estimators) != {"mle"}:
        raise InputError(
            f"edge: 'auto' (the unknown-edge bank) is the mle estimator's; got {list(estimators)}"
        )
    jobs = []
    for contact in contacts:
        idx = [i for i, r in enumerate(rows) if r.contact == contact]
        if not idx:
            continue
        for estimator in estimators:
            for inverse in inverses if estimator == "gho" else ("plain",):
                config = table1_config(contact, base, inverse=inverse, **options)
                chosen = (
                    _mle(config, edges="auto")
                    if edge == "auto"
                    else TABLE1_ESTIMATORS[estimator](config)
                )
                config = config.replace(estimator=chosen)
                parts = [
                    table1_trials(config, rows[i], num_trials, jax.random.fold_in(root, i))
                    for i in idx
                ]
                # On the host: `run_trials` splits the batch there (a jnp.concatenate
                # would compile once per leaf).
                batch = jax.tree.map(lambda *a: np.concatenate(a), *parts)
                label = f"{contact} {estimator}" + (f" {inverse}" if estimator == "gho" else "")
                jobs.append((idx, estimator, inverse, config, batch, label))

    def run(job):
        _, _, _, config, batch, label = job
        report = None if progress is None else (lambda d, t, lb=label: progress(lb, d, t))
        return run_trials(config, batch, block=block, progress=report)

    if jax.process_count() > 1:
        concurrent = 1
    elif concurrent is None:
        concurrent = 2
    if concurrent > 1 and len(jobs) > 1:
        with concurrent_futures.ThreadPoolExecutor(min(concurrent, len(jobs))) as pool:
            results = list(pool.map(run, jobs))
    else:
        results = [run(job) for job in jobs]
    for (idx, estimator, inverse, config, _, _), result in zip(jobs, results, strict=True):
        for k, i in enumerate(idx):
            part = jax.tree.map(lambda a, k=k: a[k * num_trials : (k + 1) * num_trials], result)
            raw[(i, estimator, inverse)] = part
            row = rows[i]
            records.append(
                {
                    "contact": row.contact,
                    "a_F": row.a_F,
                    "lambda": row.lam,
                    "estimator": estimator,
                    "inverse": inverse if estimator == "gho" else None,
                    **row_summary(part, config.estimator.flag_names()),
                    "paper_tests": row.paper_tests,
                    "paper_successes": row.paper_successes,
                    "paper_mean_time": row.paper_mean_time,
                }
            )
            if edge == "auto":
                true_edge = int(config.system.edge)
                records[-1]["edge_accuracy"] = float(np.mean(np.asarray(part.edge) == true_edge))
    order = {(r.contact, r.a_F, r.lam): i for i, r in enumerate(rows)}
    records.sort(key=lambda d: (order[(d["contact"], d["a_F"], d["lambda"])], d["estimator"]))
    return records, raw
