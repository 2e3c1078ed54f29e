"""The pushing system: object, contact edge, finger, friction and gravity.

`PushSystem` is the immutable parameter pytree every model function takes first.
It is validated once, at construction, outside `jit`.
"""

from __future__ import annotations

import math
import operator

import equinox as eqx
import jax
import jax.numpy as jnp

from .._errors import InputError
from .._types import Array
from ._geometry import Finger, Polygon

__all__ = ["PushSystem", "known_contact"]

#: The contact modes an observer or estimator can take as known.
OBSERVED_CONTACTS = ("frictionless", "rolling")


def _number(value, where: str, *, positive=False, nonnegative=False, allow_inf=False) -> float:
    if isinstance(value, bool):
        raise InputError(f"{where}: must be a number, got {value!r}")
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{where}: must be a number, got {value!r}") from None
    if math.isnan(x) or (math.isinf(x) and not (allow_inf and x > 0)):
        raise InputError(f"{where}: must be finite{' or inf' if allow_inf else ''}, got {x}")
    if positive and not x > 0:
        raise InputError(f"{where}: must be > 0, got {x}")
    if nonnegative and not x >= 0:
        raise InputError(f"{where}: must be >= 0, got {x}")
    return x


class PushSystem(eqx.Module):
    """A disk finger pushing one edge of a polygon on a table (docs: Model).

    **Arguments**

    - `polygon`: the object, a `pushjax.Polygon` (or its vertices).
    - `edge`: index of the contact edge, from `vertices[edge]` to `vertices[edge+1]`
      in the order given. Its line must have the centroid strictly on its inner side
      (`d > 0`).
    - `finger_radius`: `r` > 0, cm.
    - `support_mu`: support friction coefficient μ ≥ 0.
    - `contact_mu`: finger–object friction μ_c ≥ 0: `0` is frictionless contact,
      `inf` allows rolling only.
    - `gravity`: g > 0, cm/s² (default 981).
    - `mass`: object mass in grams (default 100); only used to report forces in dyn.
    - `support_pressure`: β in [0, 1] (default 0, uniform pressure), the fraction of
      the object's weight carried by equal point supports at its vertices
      (`pushjax.support_friction`; docs: Model, "Support pressure"). Scenario key
      `friction.pressure`.

    Every argument is validated here, outside `jit`; a bad one raises
    `pushjax.InputError` naming its scenario key (e.g. `friction.support`). The edge
    quantities are available as properties: `d` (cm), `u_lo`, `u_hi` (cm), `rho` (the
    radius of gyration ρ, cm), `edge_tangent` ($t_b$) and `edge_normal` ($n_b$).
    """

    polygon: Polygon
    edge: Array
    finger_radius: Array
    support_mu: Array
    contact_mu: Array
    gravity: Array
    mass: Array
    support_pressure: Array

    def __init__(
        self,
        polygon,
        edge: int = 0,
        finger_radius=1.0,
        support_mu=0.3,
        contact_mu=0.0,
        gravity=981.0,
        mass=100.0,
        support_pressure=0.0,
    ):
        if not isinstance(polygon, Polygon):
            polygon = Polygon(polygon, where="object.vertices")
        n = polygon.num_edges
        try:
            if isinstance(edge, bool):
                raise TypeError
            edge = operator.index(edge)
        except TypeError:
            raise InputError(
                f"object.contact_edge: must be an integer edge index, got {edge!r}"
            ) from None
        if not 0 <= edge < n:
            raise InputError(f"object.contact_edge: must be in 0..{n - 1}, got {edge}")
        d = float(polygon.edge_distance[edge])
        if d <= 1e-12 * float(polygon.circumradius):
            raise InputError(
                f"object.contact_edge: edge {edge} has the centroid on or outside its line "
                f"(d = {d:.4g} cm); the finger must push an edge with d > 0"
            )
        self.polygon = polygon
        self.edge = jnp.asarray(edge)
        self.finger_radius = Finger(finger_radius).radius
        self.support_mu = jnp.asarray(_number(support_mu, "friction.support", nonnegative=True))
        self.contact_mu = jnp.asarray(
            _number(contact_mu, "friction.contact", nonnegative=True, allow_inf=True)
        )
        self.gravity = jnp.asarray(_number(gravity, "friction.gravity", positive=True))
        self.mass = jnp.asarray(_number(mass, "object.mass", positive=True))
        beta = _number(support_pressure, "friction.pressure")
        if not 0.0 <= beta <= 1.0:
            raise InputError(
                f"friction.pressure: the support pressure β must be in [0, 1] (0 uniform, "
                f"1 all on the vertices), got {beta}"
            )
        self.support_pressure = jnp.asarray(beta)

    # Edge quantities of the Model page, gathered so that `edge` may be batched.
    @property
    def d(self) -> Array:
        return self.polygon.edge_distance[self.edge]

    @property
    def u_lo(self) -> Array:
        return self.polygon.edge_u_lo[self.edge]

    @property
    def u_hi(self) -> Array:
        return self.polygon.edge_u_hi[self.edge]

    @property
    def rho(self) -> Array:
        return self.polygon.radius_of_gyration

    @property
    def edge_tangent(self) -> Array:
        return self.polygon.edge_tangent[self.edge]

    @property
    def edge_normal(self) -> Array:
        return self.polygon.edge_normal[self.edge]


def known_contact(
    system: PushSystem, contact: str | None, where: str, who: str, *, coulomb: bool = False
) -> str:
    """The contact mode an observer or estimator assumes (one of `OBSERVED_CONTACTS`,
    or `"coulomb"` where `coulomb` allows it).

    `contact` if given; else from `system.contact_mu`: 0 is frictionless, inf is
    rolling. A finite nonzero μ_c allows sliding, so the mode is not known: that is
    `"coulomb"` (sliding and sticking) for a model that allows it, and an error
    otherwise. That, a traced μ_c, an unknown name, or `"coulomb"` with μ_c = inf
    raises `ValueError` naming `where` (e.g. `"observer.contact"`); `who` names the
    model in the message.
    """
    contacts = (*OBSERVED_CONTACTS, "coulomb") if coulomb else OBSERVED_CONTACTS
    mu_c = None  # only read where needed: a given mode works with any μ_c, even traced
    if contact in (None, "coulomb"):
        try:
            mu_c = float(system.contact_mu)
        except jax.errors.ConcretizationTypeError:
            pass
    if contact is None:
        if mu_c is None:
            names = f"one of {contacts}" if coulomb else "'frictionless' or 'rolling'"
            raise InputError(f"{where}: system.contact_mu is traced; pass contact={names}")
        if mu_c == 0.0:
            contact = "frictionless"
        elif math.isinf(mu_c):
            contact = "rolling"
        elif coulomb:
            contact = "coulomb"
        else:
            raise InputError(
                f"{where}: contact friction {mu_c} allows sliding; {who} needs a known "
                "mode, pass contact='frictionless' or 'rolling'"
            )
    if contact not in contacts:
        raise InputError(f"{where}: must be one of {contacts}, got {contact!r}")
    if contact == "coulomb" and mu_c is not None and math.isinf(mu_c):
        raise InputError(
            f"{where}: 'coulomb' needs a finite contact friction; system.contact_mu is inf "
            "(rolling only: use contact='rolling')"
        )
    return contact
