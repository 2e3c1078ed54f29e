"""The `pushjax` console script (`[project.scripts]`): `pushjax._cli.main` in a process
of its own, with `EQX_ON_ERROR=nan` unless the environment sets it, and XLA's CPU
compiler told to use its classic fusion emitters (`configure_xla`).

Equinox reads `EQX_ON_ERROR` once, when it is first imported, and `import pushjax`
imports it; so this module lives outside the package, and sets the variable before
anything imports pushjax. With Equinox's default (`raise`), a runtime check inside a
compiled program (diffrax's checks of `SaveAt(ts=...)` in every trial and simulation)
is a host callback, and JAX does not write programs with host callbacks to its
persistent compilation cache. With `nan` the check is a `lax.cond` that would give
NaN instead of stopping the program; pushjax validates those inputs before compiling
(`ts` spans the validated duration, clipped to each segment), so the checks do not
fail and no result changes. The library itself never sets the variable.

`pushjax --help`, `pushjax COMMAND --help` and `--version` are answered without
importing the package (`answer_help`), so they print at once instead of after JAX's
import.
"""

import importlib.metadata
import importlib.util
import os
import sys
import types

#: XLA's CPU compiler with its newer fusion emitters spends about 1.6x longer on
#: pushjax's programs (thousands of small scalar fusions) and runs them no faster:
#: Table 1's trial programs compile in 10.4 s instead of 17.4 s (frictionless) and
#: 9.7 s instead of 15.3 s (rolling), and run in 0.60 s against 0.64 s and 0.48 s
#: against 0.74 s for 16 trials (`jaxlib` 0.10.2, 2 cores). Results differ at
#: round-off only.
FAST_COMPILE_FLAG = "--xla_cpu_use_fusion_emitters=false"
#: The `jaxlib` releases (major.minor) where the flag was checked to exist: XLA aborts
#: the process on a flag it does not know, so it is not set for any other release.
CHECKED_JAXLIB = ("0.10",)
#: JAX's switch for runs that are nearly all compiling and whose numbers are not the
#: point (the benchmarks' quick modes, the test suite's subprocesses, kernels and
#: behaviour-only files): `jax_disable_most_optimizations`, XLA's backend (LLVM)
#: optimisation level 0 with its expensive passes off. The same programs (the HLO),
#: their machine code unoptimised: they compile in about 0.6x the time and run slower.
#: An environment variable, so that it reaches subprocesses, and JAX's own, so that it
#: works with any `jaxlib`; in a running process `jax.config.update(
#: "jax_disable_most_optimizations", True)` does the same. Never set by the console
#: script.
QUICK_COMPILE_ENV = {"JAX_DISABLE_MOST_OPTIMIZATIONS": "1"}


def configure_xla() -> bool:
    """Add `FAST_COMPILE_FLAG` to `XLA_FLAGS`, before JAX starts, and say if it did.

    Left alone when `XLA_FLAGS` already sets `xla_cpu_use_fusion_emitters` (the user's
    choice wins), when `PUSHJAX_XLA_DEFAULTS=1`, or when the installed `jaxlib` is not
    one of `CHECKED_JAXLIB`. Only entry points call it (the console script, the
    benchmarks, the test suite); `import pushjax` changes no flag.
    """
    if os.environ.get("PUSHJAX_XLA_DEFAULTS") == "1":
        return False
    return add_xla_flag(FAST_COMPILE_FLAG)


def add_xla_flag(flag: str) -> bool:
    """Append `flag` (`--name=value`) to `XLA_FLAGS`, before JAX starts, and say if it
    did: not when `XLA_FLAGS` names the flag already (the user's choice wins), nor when
    the installed `jaxlib` is not one of `CHECKED_JAXLIB` (XLA aborts the process on a
    flag it does not know). Used by `configure_xla`."""
    flags = os.environ.get("XLA_FLAGS", "")
    if flag.split("=", 1)[0].lstrip("-") in flags or not jaxlib_checked():
        return False
    os.environ["XLA_FLAGS"] = f"{flags} {flag}".strip()
    return True


def jaxlib_checked() -> bool:
    """Whether the installed `jaxlib` is one of `CHECKED_JAXLIB` (major.minor), where
    the XLA flags that pushjax's entry points set were checked to exist."""
    try:
        version = importlib.metadata.version("jaxlib")
    except importlib.metadata.PackageNotFoundError:
        return False
    return ".".join(version.split(".")[:2]) in CHECKED_JAXLIB


#: Options that make the command line print and exit without running a command.
HELP_OPTIONS = ("-h", "--help", "--version")


def answer_help(argv: list[str]) -> int | None:
    """Answer `--help`, `COMMAND --help`, `--version` or no command at all without
    importing the `pushjax` package, whose `__init__` imports JAX (seconds): returns the
    exit code, or None when the command line runs a command after all.

    The command modules import the library only inside their `run`, so their parsers
    are built from `pushjax._cli` loaded under a bare stand-in for the package (its
    directory, no `__init__`). Nothing loaded that way is kept: the stand-in and its
    modules are dropped before this returns, and a command runs on the real package.
    """
    options = argv[: argv.index("--")] if "--" in argv else argv
    if options and not any(option in HELP_OPTIONS for option in options):
        return None
    spec = importlib.util.find_spec("pushjax")
    if spec is None or not spec.submodule_search_locations or "pushjax" in sys.modules:
        return None
    package = types.ModuleType("pushjax")
    package.__path__ = list(spec.submodule_search_locations)
    sys.modules["pushjax"] = package
    try:
        from pushjax._cli._main import answer_without_running

        return answer_without_running(argv)
    finally:
        for name in [n for n in sys.modules if n == "pushjax" or n.startswith("pushjax.")]:
            del sys.modules[name]


def main() -> int:
    os.environ.setdefault("EQX_ON_ERROR", "nan")
    configure_xla()
    code = answer_help(sys.argv[1:])
    if code is not None:
        return code
    from pushjax._cli import main as cli_main

    return cli_main()
