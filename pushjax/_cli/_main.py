"""The `pushjax` command line.

Each command lives in its own module with a `register(subparsers)` function that adds
its sub-parser and sets `run=callable(args) -> int`.

Errors a user can fix raise `pushjax.InputError` (a bad scenario, recording, option
or value; `ScenarioError`, `RecordingError` and `CLIError` are subclasses), or
`OSError` for a file that cannot be read or written. They print one line,
`pushjax: error: ...`, on stderr and exit with code 2, without a traceback. Any other
exception is a bug: it propagates with its traceback. `--debug` (before or after the
command) prints the traceback of an input error too.

Output: a command writes its files before it prints what it wrote, and a closed stdout
(`pushjax ... | head -1`) ends it quietly at its next line, as it would end a Unix tool,
with the exit code a shell reports for SIGPIPE (141): what was written stays written.

Help costs no JAX: the command modules import the library inside their `run`, so that
the console script can answer `--help` and `--version` without importing the package
(`answer_without_running`; JAX alone takes seconds to import).

Every command compiles into JAX's persistent compilation cache (`pushjax._cli._cache`:
`$PUSHJAX_CACHE_DIR`, else `~/.cache/pushjax/jax`), so that a later run with the same
settings does not compile again; `--no-cache` (before or after the command) or
`PUSHJAX_NO_CACHE=1` switches it off.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import traceback

from .._errors import InputError
from ._cache import configure_compile_cache

__all__ = ["CLIError", "main"]

#: The exit code after stdout was closed: 128 + SIGPIPE, what a shell reports for a
#: Unix tool that a closed pipe ended.
EXIT_BROKEN_PIPE = 141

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


def answer_without_running(argv: list[str]) -> int | None:
    """Answer a command line that runs no command (`--help`, `COMMAND --help`,
    `--version`, no command at all) and return its exit code; None when it names a
    command to run, or has an error (which `main` reports).

    It imports no more than the command modules do at their top (no JAX), so the
    console script calls it before the package is imported.
    """
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        if getattr(args, "run", None) is not None:
            return None
        parser.print_help()
        sys.stdout.flush()
        return 2
    except SystemExit as e:  # --help and --version print and exit
        sys.stdout.flush()
        return e.code if isinstance(e.code, int) else 0
    except BrokenPipeError:
        return _stdout_closed()
    except InputError:
        return None


def _stdout_closed() -> int:
    """After a write to a closed stdout: stdout goes to the null device, so that the
    interpreter's last flush does not fail again, and the exit code is
    `EXIT_BROKEN_PIPE`."""
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, sys.stdout.fileno())
    except (OSError, ValueError):  # stdout has no descriptor (a test's capture)
        pass
    finally:
        os.close(null)
    return EXIT_BROKEN_PIPE


def main(argv: list[str] | None = None) -> int:
    """Run the command line `argv` (default `sys.argv[1:]`); returns the exit code.

    0 on success, 2 on an input error (one line on stderr), 130 on Ctrl-C, 141 when
    stdout was closed (quietly: see the module docs). Any other exception propagates.
    """
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        if getattr(args, "run", None) is None:
            parser.print_help()
            return 2
        configure_compile_cache(no_cache=getattr(args, "no_cache", False))
        code = int(args.run(args) or 0)
        sys.stdout.flush()  # a closed pipe shows here, not at the interpreter's exit
        return code
    except BrokenPipeError:  # an OSError, but not an error of the user's input
        return _stdout_closed()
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
