"""The `pushjax` command line.

Each command lives in its own module with a `register(subparsers)` function that adds
its sub-parser and sets `run=callable(args) -> int`.

Errors a user can fix raise `pushjax.InputError` (a bad scenario, recording, option
or value; `ScenarioError`, `RecordingError` and `CLIError` are subclasses), or
`OSError` for a file that cannot be read or written. They print one line,
`pushjax: error: ...`, on stderr and exit with code 2, without a traceback. Any other
exception is a bug: it propagates with its traceback. `--debug` (before or after the
command) prints the traceback of an input error too.

Every command compiles into JAX's persistent compilation cache (`pushjax._cli._cache`:
`$PUSHJAX_CACHE_DIR`, else `~/.cache/pushjax/jax`), so that a later run with the same
settings does not compile again; `--no-cache` (before or after the command) or
`PUSHJAX_NO_CACHE=1` switches it off.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import traceback

from .._errors import InputError
from ._cache import configure_compile_cache

__all__ = ["CLIError", "main"]

#: Modules that define a `register(subparsers)` function, in `--help` order.
COMMANDS = [
    "pushjax._cli._simulate",
    "pushjax._cli._demo",
    "pushjax._cli._observability",
    "pushjax._cli._record",
    "pushjax._cli._calibrate",
    "pushjax._cli._estimate",
    "pushjax._cli._table1",
    "pushjax._cli._figure1",
]


class CLIError(InputError):
    """A bad command line (an option or its value); printed as one line, exit code 2."""


class _Parser(argparse.ArgumentParser):
    """`argparse` with one-line errors (`CLIError`), and `--debug` and `--no-cache` flags
    on every parser."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        # SUPPRESS: a sub-parser's default must not overwrite a flag given earlier.
        self.add_argument(
            "--debug",
            action="store_true",
            default=argparse.SUPPRESS,
            help="show the full traceback of an error",
        )
        self.add_argument(
            "--no-cache",
            action="store_true",
            default=argparse.SUPPRESS,
            help="do not read or write the persistent compilation cache (also: "
            "PUSHJAX_NO_CACHE=1; default directory: $PUSHJAX_CACHE_DIR, else "
            "~/.cache/pushjax/jax)",
        )

    def error(self, message):  # one line, exit 2, as for every other user error
        raise CLIError(f"{self.prog}: {message}")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="pushjax",
        description="Observe the pose and motion of a pushed polygon from contact.",
    )
    from .._version import __version__

    parser.add_argument("--version", action="version", version=f"pushjax {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name in COMMANDS:
        importlib.import_module(name).register(sub)
    return parser


def _wants_debug(argv: list[str]) -> bool:
    """`--debug` among the options, read before parsing so that it covers parse errors."""
    options = argv[: argv.index("--")] if "--" in argv else argv
    return "--debug" in options


def main(argv: list[str] | None = None) -> int:
    """Run the command line `argv` (default `sys.argv[1:]`); returns the exit code.

    0 on success, 2 on an input error (one line on stderr), 130 on Ctrl-C. Any other
    exception propagates.
    """
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        if getattr(args, "run", None) is None:
            parser.print_help()
            return 2
        configure_compile_cache(no_cache=getattr(args, "no_cache", False))
        return int(args.run(args) or 0)
    except (InputError, OSError) as e:
        if _wants_debug(argv):
            traceback.print_exc()
        message = " ".join(str(e).split())
        if not message.startswith("pushjax"):
            message = f"pushjax: error: {message}"
        print(message, file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("pushjax: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
