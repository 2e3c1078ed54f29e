"""Benchmark: the seeded search for Table 1's polygon, and its counts beside PAPER_HEPTAGON's.

    python benchmarks/polygon_search.py [--seed 0] [--candidates 400] [--survey 16]
        [--tighter 1e-9] [--skip-tolerance-check] [--out DIR] [--quick]

Measures, in one run:

- `pushjax.search_table1_polygon(seed, candidates)`: its wall time (compilation
  included), the candidates drawn and evaluated, the chosen index and whether the
  chosen polygon is `pushjax.TABLE1_HEPTAGON`;
- per row of `PAPER_TABLE1`, the trials whose plant stays valid to the horizon for the
  chosen polygon and for `PAPER_HEPTAGON`, side by side: from the search's code
  (`pushjax.table1_plant_counts`, vmapped over stacked systems), from the per-trial
  path (`pushjax.plant_record` on one system at a time) as the reference, and at 10×
  tighter solver tolerances;
- a survey of the first `--survey` accepted candidates: their counts, edge 0, area and
  radius of gyration ρ, so how often a random 7-gon qualifies and what size it has.

Results go to `--out` (default `results/bench_polygon_search`) as `.txt` and `.json`,
and to a page of the documentation site, `docs/results/polygon_search.md`.

Checks (exit code 1 when one fails): the search's counts agree with the per-trial
path's (in quick runs too), and, in a full run, the search chooses `TABLE1_HEPTAGON`.

`--quick`: 2 trials per row, a candidate qualifies with 1 valid plant in every row,
chunks of 2 candidates, 20 candidates drawn, 2 surveyed, no tolerance check; outputs
and the page to `--out` (default a temporary directory).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import _pushjax_cli

# The console script's XLA setting, before JAX starts (docs: "Compiling faster on CPU").
_pushjax_cli.configure_xla()

import jax  # noqa: E402
import numpy as np  # noqa: E402

import pushjax  # noqa: E402
from pushjax import PAPER_HEPTAGON, PAPER_TABLE1, TABLE1_HEPTAGON, PlantOutcome  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _quick import Targets, add_quick, out_dir, page_dir  # noqa: E402
from _results_page import code, table, write_page  # noqa: E402

ROWS = [f"{r.contact} a_F={r.a_F:g} λ={r.lam:g}" for r in PAPER_TABLE1]


@jax.jit
def _outcomes(config, trials):
    return jax.vmap(lambda trial: pushjax.plant_record(config, trial).outcome)(trials)


def per_trial_counts(vertices, seed=0, num_trials=30):
    """The reference: plant-valid trials per row, one `PushSystem` at a time."""
    base = jax.random.PRNGKey(seed)
    counts = []
    for i, row in enumerate(PAPER_TABLE1):
        mu_c = 0.0 if row.contact == "frictionless" else math.inf
        system = pushjax.PushSystem(
            vertices, edge=0, finger_radius=1.0, support_mu=0.3, contact_mu=mu_c
        )
        config = pushjax.TrialConfig(system, contact=row.contact)
        trials = pushjax.table1_trials(config, row, num_trials, jax.random.fold_in(base, i))
        outcome = np.asarray(_outcomes(config, trials))
        counts.append(int(np.sum(outcome == PlantOutcome.COMPLETED)))
    return counts


def shape(vertices) -> dict:
    system = pushjax.PushSystem(np.asarray(vertices).tolist(), edge=0)
    return {
        "edge0_cm": float(system.u_hi - system.u_lo),
        "area_cm2": float(system.polygon.area),
        "rho_cm": float(system.rho),
        "d_cm": float(system.d),
    }


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, default=0, help="the search's seed")
    p.add_argument("--candidates", type=int, help="random 7-gons drawn at most (400; quick 20)")
    p.add_argument("--survey", type=int, help="accepted candidates surveyed (16; quick 2)")
    p.add_argument("--tighter", type=float, default=1e-9, help="rtol = atol of the check")
    p.add_argument("--skip-tolerance-check", action="store_true")
    p.add_argument("--out", help="output directory (default results/bench_polygon_search)")
    add_quick(p, "2 trials per row, 20 candidates")
    args = p.parse_args(argv)
    if args.candidates is None:
        args.candidates = 20 if args.quick else 400
    if args.survey is None:
        args.survey = 2 if args.quick else 16
    # The search's criteria: Table 1's (28 of 30 in every row), or tiny ones (quick).
    num_trials, min_valid, chunk = (2, 1, 2) if args.quick else (30, 28, 8)
    if args.quick:
        args.skip_tolerance_check = True
    out = out_dir(args, "results/bench_polygon_search", "polygon_search")
    report: dict = {"seed": args.seed, "candidates": args.candidates, "num_trials": num_trials}
    lines = []

    def say(text=""):
        print(text, flush=True)
        lines.append(text)

    start = time.perf_counter()
    found = pushjax.search_table1_polygon(
        args.seed, args.candidates, min_valid=min_valid, num_trials=num_trials, chunk=chunk
    )
    search_s = time.perf_counter() - start
    if found.vertices is None:
        say(f"no candidate of {args.candidates} qualified ({search_s:.0f} s)")
        return 1
    same = bool(np.allclose(found.vertices, TABLE1_HEPTAGON, rtol=0, atol=1e-12))
    report["search"] = {
        "wall_s": search_s,
        "index": found.index,
        "generated": found.num_generated,
        "evaluated": len(found.evaluated),
        "counts": found.counts.tolist(),
        "vertices": found.vertices.tolist(),
        "is_TABLE1_HEPTAGON": same,
    }
    say(
        f"search_table1_polygon(seed={args.seed}): candidate {found.index} after "
        f"{found.num_generated} drawn, {len(found.evaluated)} evaluated, {search_s:.0f} s "
        f"(compilation included); TABLE1_HEPTAGON: {'yes' if same else 'NO'}"
    )
    say("vertices (cm): " + repr([[float(x) for x in v] for v in found.vertices]))

    polygons = {"chosen": found.vertices, "PAPER_HEPTAGON": np.asarray(PAPER_HEPTAGON, float)}
    start = time.perf_counter()
    searched = pushjax.table1_plant_counts(
        list(polygons.values()), chunk=2, num_trials=num_trials
    )
    searched_s = time.perf_counter() - start
    start = time.perf_counter()
    reference = [per_trial_counts(v, num_trials=num_trials) for v in polygons.values()]
    reference_s = time.perf_counter() - start
    tighter = None
    if not args.skip_tolerance_check:
        tighter = pushjax.table1_plant_counts(
            list(polygons.values()), chunk=2, rtol=args.tighter, atol=args.tighter
        )
    agree = bool(np.array_equal(searched, reference))
    report["counts"] = {
        name: {
            "search_code": searched[k].tolist(),
            "per_trial": reference[k],
            "tighter": None if tighter is None else tighter[k].tolist(),
            **shape(v),
        }
        for k, (name, v) in enumerate(polygons.items())
    }
    report["counts_agree"] = agree
    report["timing_s"] = {"search_code": searched_s, "per_trial": reference_s}
    header = ["row", "chosen", "chosen (per trial)", "PAPER_HEPTAGON", "PAPER (per trial)"]
    if tighter is not None:
        header[3:3] = [f"chosen ({args.tighter:g})"]
        header += [f"PAPER ({args.tighter:g})"]
    rows = []
    for i, name in enumerate(ROWS):
        row = [name, int(searched[0, i]), reference[0][i]]
        if tighter is not None:
            row.append(int(tighter[0, i]))
        row += [int(searched[1, i]), reference[1][i]]
        if tighter is not None:
            row.append(int(tighter[1, i]))
        rows.append(row)
    say()
    say(f"plant valid to 1.5 s, of {num_trials} trials per row (Table 1's trials, seed 0):")
    say("  " + " | ".join(header))
    for row in rows:
        say("  " + " | ".join(str(x) for x in row))
    say(f"search code and per-trial path agree: {'yes' if agree else 'NO'}")
    for name, v in polygons.items():
        s = shape(v)
        say(
            f"{name}: edge 0 {s['edge0_cm']:.2f} cm, area {s['area_cm2']:.1f} cm², "
            f"ρ {s['rho_cm']:.2f} cm, d {s['d_cm']:.2f} cm"
        )

    keys = jax.vmap(lambda k: jax.random.fold_in(jax.random.PRNGKey(args.seed), k))(
        np.arange(args.candidates)
    )
    vertices, accepted = map(np.asarray, jax.vmap(pushjax.random_heptagon)(keys))
    idx = np.flatnonzero(accepted)[: args.survey]
    # The search evaluated the first accepted candidates already; count only the rest.
    known = dict(zip(found.evaluated.tolist(), found.evaluated_counts, strict=True))
    todo = [int(k) for k in idx if int(k) not in known]
    start = time.perf_counter()
    if todo:
        counted = pushjax.table1_plant_counts(
            [vertices[k] for k in todo], num_trials=num_trials, chunk=chunk
        )
        known.update(zip(todo, counted))
    survey_s = time.perf_counter() - start
    survey_rows = []
    for k in idx:
        counts = known[int(k)]
        s = shape(vertices[k])
        ok = bool(np.all(counts >= min_valid))
        survey_rows.append(
            [int(k), *map(int, counts), "yes" if ok else "no"]
            + [s["edge0_cm"], s["area_cm2"], s["rho_cm"]]
        )
    qualified = sum(r[7] == "yes" for r in survey_rows)
    report["survey"] = {
        "accepted_of_drawn": [int(accepted.sum()), int(accepted.size)],
        "rows": survey_rows,
        "qualified": qualified,
        "wall_s": survey_s,
    }
    say()
    say(
        f"survey: {int(accepted.sum())} of {accepted.size} drawn are accepted (convex); "
        f"of the first {len(idx)} accepted, {qualified} qualify (>= {min_valid} in every row); "
        f"{survey_s:.0f} s"
    )
    survey_header = ["index", *[f"row {i}" for i in range(6)], "qualifies"]
    survey_header += ["edge 0 (cm)", "area (cm²)", "ρ (cm)"]
    say("  " + " | ".join(survey_header))
    for row in survey_rows:
        say("  " + " | ".join(f"{x:.2f}" if isinstance(x, float) else str(x) for x in row))

    goals = Targets(args.quick)
    goals.check(
        "counts agree",
        agree,
        "search code and per-trial path " + ("agree" if agree else "DIFFER"),
        "the vmapped search must count what the per-trial path counts",
        quick=True,
    )
    goals.check(
        "TABLE1_HEPTAGON",
        same,
        f"candidate {found.index} " + ("is" if same else "is NOT") + " TABLE1_HEPTAGON",
        "the seeded search must reproduce the polygon the package ships (seed 0)",
    )
    say()
    for line in goals.report().splitlines():
        say(line)
    text = "\n".join(lines)
    (out / "bench_polygon_search.txt").write_text(text + "\n")
    (out / "bench_polygon_search.json").write_text(json.dumps(report, indent=2, default=float))
    print(f"wrote {out}/bench_polygon_search.json, bench_polygon_search.txt")
    write_page(
        "polygon_search",
        "The Table 1 polygon search",
        [
            ("Plant-valid trials per row", table(header, rows)),
            (
                "Survey of the first accepted candidates",
                "Rows 0-5 are PAPER_TABLE1's rows; a candidate qualifies with at least "
                f"{min_valid} of {num_trials} in every row.\n\n"
                + table(survey_header, survey_rows),
            ),
            ("Report", code(text)),
        ],
        summary=(
            f"`search_table1_polygon(seed={args.seed})` chose candidate {found.index} "
            f"in {search_s:.0f} s; it is `TABLE1_HEPTAGON`: {'yes' if same else 'no'}. "
            f"The search's vmapped counts and the per-trial path agree: "
            f"{'yes' if agree else 'no'}."
        ),
        directory=page_dir(args, out),
    )
    return goals.exit_code()


if __name__ == "__main__":
    sys.exit(main())
