"""The paper's objects: the 7-gon of Jia and Erdmann's experiments."""

__all__ = ["PAPER_HEPTAGON"]

PAPER_HEPTAGON = [
    [0.0, 0.0],
    [6.0, 0.0],
    [7.0, 2.5],
    [5.5, 5.0],
    [2.5, 5.5],
    [-0.5, 4.0],
    [-1.0, 1.5],
]
"""The 7-gon of pushjax's Table 1, Figure 1 and demo: vertices in cm, counter-clockwise.

In the spirit of the paper's Figure 1 (the paper does not give its polygon). Edge 0,
from `[0, 0]` to `[6, 0]`, is the contact edge and 6 cm long, so the paper's 4.5 cm
initial errors fit on it. Pass it to `pushjax.PushSystem` or `pushjax.Polygon`.
"""
