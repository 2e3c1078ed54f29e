"""The paper's objects: the 7-gons of pushjax's versions of Jia and Erdmann's experiments."""

__all__ = ["PAPER_HEPTAGON", "TABLE1_HEPTAGON"]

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

TABLE1_HEPTAGON = [
    [0.0, 0.0],
    [6.266173779266177, 0.0],
    [9.823175119314108, 3.5278016241932155],
    [8.38719112861663, 9.126024680132575],
    [6.297357972169954, 11.099985084952788],
    [-0.8412564575242264, 10.071632787402542],
    [-1.3632403552547416, 5.121938293489992],
]
"""A random 7-gon whose Table 1 pushes stay inside the model: vertices in cm, counter-clockwise.

The paper ran Table 1 on "randomly generated polygons" without giving them; its
counts imply that its pushes stayed valid. This one was found by
`pushjax.search_table1_polygon(seed=0)` (docs: Model, "The Table 1 protocol in
pushjax"): candidate index 0, `random_heptagon(fold_in(PRNGKey(0), 0))`, the first
candidate in generation order that meets the criteria:

- edge 0, from `[0, 0]` to `[6.27, 0]`, is at least 6 cm long, so the paper's 4.5 cm
  initial errors fit on it (u₀, û₀ on the edge shrunk by 0.75 cm at each end);
- with Table 1's trials (`pushjax.table1(30, seed=0)`: row `i` from
  `fold_in(PRNGKey(0), i)`) the plant alone (`pushjax.plant_record`) ends
  `PlantOutcome.COMPLETED` in at least 28 of the 30 trials of every row.

Its plant-valid trials per row of `pushjax.PAPER_TABLE1` (frictionless a_F = 0, 10;
rolling a_F = 0 λ = 10, a_F = 0 λ = 5, a_F = 10 λ = 10, a_F = 10 λ = 5) are
30, 30, 30, 30, 30, 29 of 30, against 30, 8, 29, 28, 2, 6 for `PAPER_HEPTAGON`
(both the same at 10× tighter solver tolerances). Area 100 cm², radius of gyration
ρ = 4.02 cm (PAPER_HEPTAGON: 35 cm², 2.45 cm). Of the first 16 accepted candidates of
seed 0, the 5 that qualify have ρ ≥ 4.0 cm and the 11 that do not have ρ ≤ 3.8 cm
(`benchmarks/polygon_search.py`). Pass it to `pushjax.PushSystem` or
`pushjax.Polygon`.
"""
