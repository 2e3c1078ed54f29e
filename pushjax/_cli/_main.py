"""The `pushjax` command line.

Each command lives in its own module with a `register(subparsers)` function that adds
its sub-parser and sets `run=callable(args) -> int`. Errors a user can fix (a bad
scenario or recording, a bad option) print one line, `pushjax: error: ...`, on
stderr and exit with code 2, without a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys

__all__ = ["CLIError", "main"]

#: Modules that define a `register(subparsers)` function, in `--help` order.
COMMANDS = [
    "pushjax._cli._simulate",
    "pushjax._cli._demo",
    "pushjax._cli._observability",
    "pushjax._cli._record",
    "pushjax._cli._calibrate",
    "pushjax._cli._table1",
    "pushjax._cli._figure1",
]


class CLIError(Exception):
    """A user error; its message is printed as one line and the exit code is 2."""


class _Parser(argparse.ArgumentParser):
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


def main(argv: list[str] | None = None) -> int:
    from ._scenario import ScenarioError

    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        if getattr(args, "run", None) is None:
            parser.print_help()
            return 2
        return int(args.run(args) or 0)
    except (CLIError, ScenarioError, ValueError, OSError) as e:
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
