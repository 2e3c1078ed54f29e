"""The paper's objects: the 7-gon of Jia and Erdmann's experiments."""

__all__ = ["PAPER_HEPTAGON"]

#: A 7-gon in the spirit of the paper's Figure 1 (the paper does not give its
#: polygon). Edge 0 is 6 cm long, so the paper's 4.5 cm initial errors fit on it.
PAPER_HEPTAGON = [
    [0.0, 0.0],
    [6.0, 0.0],
    [7.0, 2.5],
    [5.5, 5.0],
    [2.5, 5.5],
    [-0.5, 4.0],
    [-1.0, 1.5],
]
