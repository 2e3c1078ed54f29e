"""The one fixed-mode plant solve: a diffrax integration of a smooth-in-time vector field.

Everything in pushjax that integrates a contact mode's equations calls
`solve_fixed_mode`: the simulator (one call per segment, see `_simulate.py`), the
trial runners of the experiments (the plant and its observer on the whole push) and
the Newton estimator's window solves. Its settings are the ones they share:

- Tsit5 (Tsitouras' 5(4) Runge–Kutta pair) unless another solver is given;
- adaptive PID steps with `rtol`, `atol`;
- steps that never straddle a jump of the vector field: with `jumps`, diffrax's
  `ClipStepSizeController` ends a step just before each jump time and starts the next
  just after it, so no Runge–Kutta stage mixes the accelerations on either side;
- `throw=False`: a failure (`max_steps` reached, a stalled step) is the returned
  solution's `result`, never an exception, so that one bad lane of a `vmap` cannot
  abort its batch.
"""

from __future__ import annotations

import diffrax

from .._types import Array

__all__ = ["solve_fixed_mode"]


def solve_fixed_mode(
    term: diffrax.AbstractTerm,
    y0,
    t0,
    t1,
    *,
    rtol: float,
    atol: float,
    max_steps: int,
    args=None,
    jumps: Array | None = None,
    ts: Array | None = None,
    save_t1: bool = False,
    dense: bool = False,
    event: diffrax.Event | None = None,
    dt0=None,
    solver: diffrax.AbstractSolver | None = None,
    adjoint: diffrax.AbstractAdjoint | None = None,
) -> diffrax.Solution:
    r"""Integrate `term` from `(t0, y0)` to `t1` (times in s) and return diffrax's `Solution`.

    **Arguments:**

    - `term`: the vector field, e.g. `diffrax.ODETerm(lambda t, y, args: ...)`, called
      with `args`.
    - `rtol`, `atol`: the PID controller's tolerances: a step is accepted when the RMS
      over the components of its error estimate divided by
      `atol + rtol max(|y_start|, |y_end|)` is at most 1.
    - `max_steps`: diffrax's bound on the number of steps (a static integer).
    - `jumps`: times `(m,)` at which the vector field may jump (the finger
      acceleration's segment ends). `None` or an empty array: no clipping.
    - `ts`, `save_t1`, `dense`: what to save. `ts` must lie in `[t0, t1]`. With both
      `ts` and `save_t1`, `sol.ts` and `sol.ys` are pairs `(at ts, at the end)`: the
      end is `t1`, or the event time when `event` fires. With only one of them they
      are that one's arrays; `dense=True` gives `sol.evaluate(t)` instead (its
      buffers grow with `max_steps`, so prefer `ts` in large batches).
    - `event`: an optional `diffrax.Event` ending the solve.
    - `dt0`: the first step; `None` lets the controller choose it from the field at
      `t0`.
    - `solver`: a diffrax solver (default `diffrax.Tsit5()`).
    - `adjoint`: how to differentiate through the solve (default: diffrax's, i.e.
      `RecursiveCheckpointAdjoint`); `diffrax.ForwardMode()` for `jax.jvp`/`jacfwd`.

    **Returns:** the `diffrax.Solution`. `sol.result` is `diffrax.RESULTS.successful`,
    `diffrax.RESULTS.event_occurred`, or a failure; on a failure the saved values past
    the time reached are `inf`.
    """
    controller = diffrax.PIDController(rtol=rtol, atol=atol)
    if jumps is not None and jumps.shape[0] > 0:  # (an empty jump_ts is an error in diffrax)
        controller = diffrax.ClipStepSizeController(controller, jump_ts=jumps)
    return diffrax.diffeqsolve(
        term,
        diffrax.Tsit5() if solver is None else solver,
        t0,
        t1,
        dt0,
        y0,
        args=args,
        saveat=_save_at(ts, save_t1, dense),
        stepsize_controller=controller,
        event=event,
        max_steps=max_steps,
        throw=False,
        **({} if adjoint is None else {"adjoint": adjoint}),
    )


def _save_at(ts, save_t1: bool, dense: bool) -> diffrax.SaveAt:
    """The `diffrax.SaveAt` of `solve_fixed_mode`: samples at `ts`, then the end."""
    if ts is not None and save_t1:
        subs = [diffrax.SubSaveAt(ts=ts), diffrax.SubSaveAt(t1=True)]
        return diffrax.SaveAt(subs=subs, dense=dense)
    if ts is None and not save_t1 and not dense:
        raise ValueError("solve_fixed_mode: nothing to save (pass ts, save_t1 or dense)")
    return diffrax.SaveAt(ts=ts, t1=save_t1, dense=dense)
