"""What a simulated push returns: its `Trajectory` of samples and its `Outcome`."""

from __future__ import annotations

import enum

import equinox as eqx
import jax
import jax.numpy as jnp

from .._model._dynamics import ContactForce, mode_vector_field, world_pose
from .._model._push import Push, finger_motion
from .._model._system import PushSystem
from .._types import Array

__all__ = ["Outcome", "Trajectory", "TRAJECTORY_COLUMNS", "trajectory"]

#: The columns of a `Trajectory` (and of `pushjax simulate`'s CSV), in order: time (s),
#: the reduced state `s, u` (cm), `omega` (rad/s), `v_T` (cm/s), the world pose `x, y`
#: (cm), `theta` (rad), the contact force `f_n, f_t` (dyn), and the `pushjax.Mode`.
TRAJECTORY_COLUMNS = ("t", "s", "u", "omega", "v_T", "x", "y", "theta", "f_n", "f_t", "mode")


class Outcome(enum.IntEnum):
    """How a simulated push ended (a per-trial status, never an exception).

    `COMPLETED` (the push ran its duration), `LEFT_EDGE`, `SEPARATED`, `SOLVER_FAILED`,
    `TOO_MANY_SWITCHES`, `INCONSISTENT` (no consistent contact mode: Painlevé, or slip
    in rolling-only contact), `INVALID_INITIAL`, `AT_REST` (see each member's comment).
    `label` is the lower-case name used in CSV and JSON output.
    """

    COMPLETED = 0
    LEFT_EDGE = 1  # the contact reached an end of the edge at `end_time`
    SEPARATED = 2  # f_n < 0: the finger lost contact at `end_time`
    SOLVER_FAILED = 3  # max_steps reached or a non-finite state
    TOO_MANY_SWITCHES = 4  # more mode switches than `max_switches` (chattering)
    INCONSISTENT = 5  # no consistent contact mode (Painlevé sliding, or slip when rolling only)
    INVALID_INITIAL = 6  # initial state non-finite or contact not inside the edge
    AT_REST = 7  # the object came to rest on the table (static friction: outside the model)

    @property
    def label(self) -> str:
        return self.name.lower()


class Trajectory(eqx.Module):
    """A simulated push sampled at `t` (shape `(N,)` per field; `(B, N)` when vmapped).

    Columns follow `TRAJECTORY_COLUMNS`: `t, s, u, omega, v_T` (the reduced state),
    `x, y, theta` (world pose, see `pushjax.world_pose`), `f_n, f_t` (contact force on
    the object along `n` and `T`, in dyn) and `mode` (`pushjax.Mode`). `t` is the
    sample grid `linspace(0, duration, N)`, except that a push that ended early
    (an event) gets one extra valid sample exactly at `end_time`, in place of the
    first grid point after it. Later samples have `valid = False` and hold the final
    values (finite, never NaN).

    `outcome` is an `Outcome` integer, `end_time` the time the push ended (the event
    time, or the duration), `final_state` the state then, and `num_switches` the
    number of contact-mode switches.
    """

    t: Array
    s: Array
    u: Array
    omega: Array
    v_T: Array
    x: Array
    y: Array
    theta: Array
    f_n: Array
    f_t: Array
    mode: Array
    valid: Array
    outcome: Array
    end_time: Array
    final_state: Array
    num_switches: Array

    def columns(self) -> dict[str, Array]:
        return {name: getattr(self, name) for name in TRAJECTORY_COLUMNS}


def trajectory(
    system: PushSystem,
    push: Push,
    ts: Array,
    states: Array,
    modes: Array,
    valid: Array,
    outcome,
    end_time,
    final_state: Array,
    num_switches,
    forces: Array | None = None,
) -> Trajectory:
    """Assemble a `Trajectory` from the states `(N, 4)` and modes `(N,)` at times `ts`.

    Adds the derived columns at each sample: the world pose (`world_pose`, from the
    finger position $p_F(t)$) and the contact force of the sample's mode, scaled from
    per unit mass (cm/s²) to dyn by the object's mass. The finger inputs are read at
    `min(t, end_time)`, so the hold samples after an early end show the final force.
    `forces`: `(N, 2)` those contact forces `(f_n, f_t)` per unit mass, where the
    caller has them already (the grid simulator evaluates them in its steps), in
    place of evaluating them here.
    """
    p_F, v_F, a_F = jax.vmap(finger_motion, in_axes=(None, 0))(push, jnp.minimum(ts, end_time))
    pose = jax.vmap(world_pose, in_axes=(None, 0, 0))(system, states, p_F)
    if forces is None:
        _, force = jax.vmap(mode_vector_field, in_axes=(None, 0, 0, 0, 0))(
            system, modes, states, v_F, a_F
        )
    else:
        force = ContactForce(forces[:, 0], forces[:, 1])
    return Trajectory(
        t=ts,
        s=states[:, 0],
        u=states[:, 1],
        omega=states[:, 2],
        v_T=states[:, 3],
        x=pose[:, 0],
        y=pose[:, 1],
        theta=pose[:, 2],
        f_n=system.mass * force.normal,
        f_t=system.mass * force.tangential,
        mode=modes,
        valid=valid,
        outcome=jnp.asarray(outcome).astype(jnp.int32),
        end_time=end_time,
        final_state=final_state,
        num_switches=jnp.asarray(num_switches),
    )
