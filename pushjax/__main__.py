"""`python -m pushjax`: the command line, as the `pushjax` console script.

Unlike the console script (`_pushjax_cli`), this runs after `import pushjax` has
imported Equinox, so it keeps the environment's `EQX_ON_ERROR`: with Equinox's
default, programs with runtime checks are compiled again in each process (JAX does not
cache programs with host callbacks). Set `EQX_ON_ERROR=nan` to cache them too.
"""

import sys

from ._cli._main import main

sys.exit(main())
