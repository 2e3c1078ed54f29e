"""Shape aliases for arrays and the state vectors used across pushjax.

All physics is float64 (see `pushjax/__init__.py`). Lengths are in cm, times in
s, angles in rad inside the library (degrees only in scenario files and CLI),
and forces per unit mass (cm/s²) unless a name says `dyn`.
"""

from jaxtyping import Array, ArrayLike, Bool, Float, Int

Scalar = Float[Array, ""]
ScalarLike = float | Float[ArrayLike, ""]
Vector2 = Float[Array, "2"]
Vertices = Float[Array, "n 2"]

#: Reduced contact state `(s, u, omega, v_T)` (MODEL.md): arc length on the
#: finger (cm), edge coordinate (cm), angular velocity (rad/s), tangential
#: centroid velocity (cm/s).
ContactState = Float[Array, "4"]

#: Discrete contact mode, see `pushjax.Mode`.
ModeInt = Int[Array, ""]
BoolScalar = Bool[Array, ""]

__all__ = [
    "Array",
    "ArrayLike",
    "BoolScalar",
    "ContactState",
    "ModeInt",
    "Scalar",
    "ScalarLike",
    "Vector2",
    "Vertices",
]
