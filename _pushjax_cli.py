"""The `pushjax` console script (`[project.scripts]`): `pushjax._cli.main` in a process
of its own, with `EQX_ON_ERROR=nan` unless the environment sets it.

Equinox reads `EQX_ON_ERROR` once, when it is first imported, and `import pushjax`
imports it; so this module lives outside the package, and sets the variable before
anything imports pushjax. With Equinox's default (`raise`), a runtime check inside a
compiled program (diffrax's checks of `SaveAt(ts=...)` in every trial and simulation)
is a host callback, and JAX does not write programs with host callbacks to its
persistent compilation cache. With `nan` the check is a `lax.cond` that would give
NaN instead of stopping the program; pushjax validates those inputs before compiling
(`ts` spans the validated duration, clipped to each segment), so the checks do not
fail and no result changes. The library itself never sets the variable.
"""

import os


def main() -> int:
    os.environ.setdefault("EQX_ON_ERROR", "nan")
    from pushjax._cli import main as cli_main

    return cli_main()
