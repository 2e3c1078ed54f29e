"""Shared CI-sized calibration cases, all of one shape, so that one program serves them.

Every recording here has 201 samples (0.5 s at 400 Hz) and at most 4 acceleration
segments (pushes are padded to a multiple of 4), so `pushjax.synthetic_recording`,
`pushjax.calibrate` and the `record` / `calibrate` commands all run the same jitted
simulation (`_model_forces`, one push at a time on CPU, at the default rtol = atol =
1e-10). Within a test module it is traced and compiled once. The in-memory caches are
emptied after every module (`jax.clear_caches` in conftest.py), so each module that
uses it traces it again; the compiled program itself is then loaded from the run's
persistent compilation cache (conftest.py) when another module, or another xdist
worker, has written it already, or on a later run of the same checkout, and compiled
again otherwise (a fresh clone, or two workers reaching it at the same time).
`clean_recordings` is cached per process (`functools.cache`): the NumPy recordings,
not the program.
"""

from __future__ import annotations

import functools
import math
import textwrap

import jax
import numpy as np

import pushjax

HEPTAGON = [[0.0, 0.0], [6.0, 0.0], [7.0, 2.5], [5.5, 5.0], [2.5, 5.5], [-0.5, 4.0], [-1.0, 1.5]]
DURATION = 0.5
RATE = 400.0
NORMAL_ANGLE = math.pi / 2
#: True sensor: about 1-2.5 degrees of angle bias on forces of 15000-30000 dyn.
TRUE_OFFSET = np.array([600.0, -400.0])
TRUE_ROTATION = math.radians(1.5)
#: Noise per bridge, dyn: about 0.3-0.6 degrees of angle scatter.
NOISE = 150.0
#: (finger velocity, acceleration segments, true u0) of each recording.
PUSHES = [
    ([0.0, 5.0], [[0.2, 0.0, 10.0]], 0.8),
    ([1.0, 5.0], [[0.5, 0.0, 0.0]], -1.2),
    ([-1.0, 4.0], [[0.1, 0.0, 0.0], [0.2, 3.0, 5.0]], 0.3),
]


def system(contact_mu=0.0):
    return pushjax.PushSystem(
        HEPTAGON, edge=0, finger_radius=1.0, support_mu=0.3, contact_mu=contact_mu, mass=100.0
    )


def true_sensor():
    return pushjax.ForceSensor(TRUE_OFFSET, TRUE_ROTATION)


def true_contacts():
    return np.array([u0 for _, _, u0 in PUSHES])


@functools.cache
def clean_recordings() -> tuple:
    """Noise-free synthetic recordings of `PUSHES` with the true sensor."""
    sys_ = system()
    recs = []
    for velocity, segments, u0 in PUSHES:
        push = pushjax.Push(velocity, segments)
        x0 = pushjax.initial_state(sys_, push, u0, NORMAL_ANGLE)
        recs.append(
            pushjax.synthetic_recording(
                sys_, push, x0, DURATION, true_sensor(), 0.0, jax.random.key(0), rate=RATE
            )
        )
    return tuple(recs)


def noisy_recordings(seed: int, noise: float = NOISE) -> list:
    """`clean_recordings` plus white Gaussian bridge noise (independent per seed)."""
    rng = np.random.default_rng(seed)
    return [
        pushjax.check_recording(r.t, r.finger, r.raw + noise * rng.standard_normal(r.raw.shape))
        for r in clean_recordings()
    ]


def scenario_text(velocity, segments, contact, duration=DURATION) -> str:
    return textwrap.dedent(
        f"""
        [object]
        vertices = {HEPTAGON}
        contact_edge = 0
        mass = 100.0
        [finger]
        radius = 1.0
        [friction]
        support = 0.3
        contact = 0.0
        [push]
        velocity = {list(velocity)}
        acceleration = {[list(s) for s in segments]}
        duration = {duration}
        [initial]
        contact = {contact}
        normal_angle = 90.0
        """
    )
