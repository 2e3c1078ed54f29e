"""Shape aliases for arrays and the state vectors used across pushjax.

All physics is float64 (see `pushjax/__init__.py`). Lengths are in cm, times in
s, angles in rad inside the library (degrees only in scenario files and CLI),
and forces per unit mass (cm/s²) unless a name says `dyn`.
"""

from jaxtyping import Array, ArrayLike, Float

ScalarLike = float | Float[ArrayLike, ""]
Vector2 = Float[Array, "2"]

#: Reduced contact state `(s, u, omega, v_T)` (docs/model.md): arc length on the
#: finger (cm), edge coordinate (cm), angular velocity (rad/s), tangential
#: centroid velocity (cm/s).
ContactState = Float[Array, "4"]

__all__ = ["Array", "ContactState", "ScalarLike", "Vector2"]
