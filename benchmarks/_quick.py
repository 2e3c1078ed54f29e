"""What the benchmark scripts share for `--quick` runs and for their targets.

- `add_quick(parser, what)`: the `--quick` flag. A quick run goes through the same
  code paths as the full one at the smallest sizes, in seconds to tens of seconds
  (mostly XLA compiling), so that CI (`benchmarks/run_quick.py`) notices a benchmark
  that broke. Its numbers mean nothing.
- `out_dir(args, default)`: where a run writes its raw output. A quick run without
  `--out` writes to a new temporary directory, never to the full run's default.
- `out_file(args, default, filename)`: the same for a run that writes one report
  file: `--out` names the file, or a directory to put `filename` in.
- `page_dir(args)`: where `_results_page.write_page` puts the Markdown page: `None`
  (the documentation site's `docs/results/`) for a full run, the run's output
  directory for a quick one, so quick numbers never reach the site.
- `Targets`: the statistical targets of a full run, each stated with its reason,
  checked, printed, and turned into the exit code (`Targets.exit_code()`: 1 if a full
  run missed one). In a quick run every target is still computed and printed, but
  those marked `quick=False` (meaningless at a couple of trials) are not asserted.
- `binomial_region(n, p)`: the counts a Binomial(n, p) count falls outside with
  probability at most `alpha` (two-sided), for coverage-type targets.
"""

from __future__ import annotations

import argparse
import math
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

#: Two-sided level of the binomial acceptance regions: a correct estimator fails a
#: coverage target with probability at most 1%.
ALPHA = 0.01


def add_quick(parser: argparse.ArgumentParser, what: str) -> None:
    parser.add_argument(
        "--quick",
        action="store_true",
        help=f"smoke run, seconds: {what}; writes to --out (default: a temporary "
        "directory), never to docs/results/, and asserts no statistical target",
    )


def out_dir(args: argparse.Namespace, default: str | Path, name: str) -> Path:
    """`args.out`, else `default` for a full run or a fresh temporary directory for a
    quick one; created."""
    if getattr(args, "out", None):
        path = Path(args.out)
    elif getattr(args, "quick", False):
        path = Path(tempfile.mkdtemp(prefix=f"pushjax-quick-{name}-"))
    else:
        path = Path(default)
    path.mkdir(parents=True, exist_ok=True)
    return path


def out_file(args: argparse.Namespace, default: str | Path, filename: str) -> Path:
    """The report file: `args.out` (a file, or a directory or suffix-less path to hold
    `filename`), else `default` for a full run or `filename` in a fresh temporary
    directory for a quick one. Not created."""
    if getattr(args, "out", None):
        path = Path(args.out)
    elif getattr(args, "quick", False):
        path = Path(tempfile.mkdtemp(prefix=f"pushjax-quick-{Path(filename).stem}-"))
    else:
        path = Path(default)
    return path / filename if path.is_dir() or not path.suffix else path


def page_dir(args: argparse.Namespace, out: Path) -> Path | None:
    """Where the results page goes: the site's `docs/results/` (None) unless quick."""
    return out if getattr(args, "quick", False) else None


def binomial_region(n: int, p: float, alpha: float = ALPHA) -> tuple[int, int]:
    """`(lo, hi)`: a Binomial(n, p) count is below `lo` with probability at most
    `alpha / 2`, and above `hi` with probability at most `alpha / 2`."""
    from scipy.stats import binom

    if n <= 0:
        return 0, 0
    lo = int(binom.ppf(alpha / 2, n, p))
    if binom.cdf(lo, n, p) <= alpha / 2:  # ppf's rounding: P(X < lo) <= alpha/2
        lo += 1
    hi = int(binom.ppf(1 - alpha / 2, n, p))
    return lo, hi


def binomial_lower(n: int, p: float, alpha: float = ALPHA) -> int:
    """The smallest count `k` with P(Binomial(n, p) < k) <= alpha (one-sided)."""
    from scipy.stats import binom

    if n <= 0:
        return 0
    k = int(binom.ppf(alpha, n, p))
    if binom.cdf(k, n, p) <= alpha:
        k += 1
    return k


def chi2_rms_bound(n: int, alpha: float = ALPHA) -> float:
    """Upper `1 - alpha` quantile of sqrt(χ²(n) / n): the RMS of n standard normal
    z-scores exceeds it with probability `alpha`."""
    from scipy.stats import chi2

    return math.sqrt(chi2.ppf(1 - alpha, n) / n) if n > 0 else math.inf


@dataclass
class Target:
    name: str
    ok: bool
    value: str
    reason: str
    quick: bool


@dataclass
class Targets:
    """Targets checked by one run; `exit_code()` is 1 if an asserted one was missed."""

    quick: bool
    items: list[Target] = field(default_factory=list)

    def check(self, name: str, ok, value, reason: str, *, quick: bool = False) -> bool:
        """Record target `name` (`ok`: met; `value`: what was measured; `reason`: why
        this is the target). `quick=True`: asserted in quick runs too."""
        self.items.append(Target(name, bool(ok), str(value), reason, quick))
        return bool(ok)

    def asserted(self, t: Target) -> bool:
        return t.quick or not self.quick

    def missed(self) -> list[Target]:
        return [t for t in self.items if not t.ok and self.asserted(t)]

    def lines(self) -> list[str]:
        out = []
        for t in self.items:
            state = "met" if t.ok else "MISSED"
            if not self.asserted(t):
                state += " (not asserted: quick run)"
            out.append(f"target {t.name}: {state}: {t.value} [{t.reason}]")
        return out

    def rows(self) -> list[list[str]]:
        """`[target, measured, met, reason]` rows for a results page."""
        return [[t.name, t.value, "yes" if t.ok else "NO", t.reason] for t in self.items]

    def report(self) -> str:
        lines = self.lines()
        missed = self.missed()
        asserted = sum(map(self.asserted, self.items))
        if missed:
            lines.append(
                f"{len(missed)} of {asserted} asserted targets missed: "
                + ", ".join(t.name for t in missed)
            )
        else:
            lines.append(f"all {asserted} asserted targets met")
        if asserted < len(self.items):
            lines[-1] += f" ({len(self.items) - asserted} not asserted in a quick run)"
        return "\n".join(lines)

    def exit_code(self) -> int:
        return 1 if self.missed() else 0
