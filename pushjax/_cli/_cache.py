"""The command line's persistent compilation cache: compile once, reuse in later runs.

Every `pushjax` command writes the programs it compiles to JAX's persistent compilation
cache, so a second `pushjax table1` (or any command with the same settings) in a new
process loads them instead of compiling again. The cache directory is, in order:

1. `$PUSHJAX_CACHE_DIR`;
2. `$JAX_COMPILATION_CACHE_DIR`, if the user has configured JAX's own;
3. `$XDG_CACHE_HOME/pushjax/jax`;
4. `~/.cache/pushjax/jax`.

`PUSHJAX_NO_CACHE=1` or the global `--no-cache` flag switches the cache off (JAX's own
too, for that process). Only the command line does this: importing the library
changes no JAX setting other than `jax_enable_x64`.

JAX does not store programs with host callbacks, which Equinox's runtime checks are
unless `EQX_ON_ERROR=nan` (or `off`) was set before Equinox was imported; the console
script (`_pushjax_cli`, outside the package) sets it for its own process.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["cache_directory", "configure_compile_cache"]

#: Programs that compile faster than this (seconds) are not written. Every trial,
#: simulation and observer program takes several seconds (Table 1's two: 27-29 s on 2
#: busy cores, loaded again in under 1 s), and below JAX's default of 1 s lie the
#: random-number programs that draw the trials (0.3-0.7 s). The rest are single array
#: operations: a Table 1 run compiles 57 of them in 2.8 s in all, too little to be
#: worth 57 more files. `JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS` overrides.
MIN_COMPILE_TIME_S = 0.5


def _disabled(no_cache: bool) -> bool:
    return no_cache or os.environ.get("PUSHJAX_NO_CACHE", "").strip() not in ("", "0")


def cache_directory() -> Path:
    """The cache directory the rules above give (not created here)."""
    for name in ("PUSHJAX_CACHE_DIR", "JAX_COMPILATION_CACHE_DIR"):
        if os.environ.get(name):
            return Path(os.environ[name]).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base).expanduser() / "pushjax" / "jax"


def configure_compile_cache(no_cache: bool = False) -> Path | None:
    """Switch JAX's persistent compilation cache on in `cache_directory()`, or off with
    `no_cache` or `PUSHJAX_NO_CACHE`; returns the directory (None when off).

    Call it before the command compiles anything it should cache. Importing pushjax
    already compiled (and may have initialised JAX's cache with the setting of that
    time), so the cache object is reset to take the new setting.
    """
    import jax
    from jax.experimental.compilation_cache import compilation_cache

    if _disabled(no_cache):
        jax.config.update("jax_enable_compilation_cache", False)
        compilation_cache.reset_cache()
        return None
    path = cache_directory()
    jax.config.update("jax_enable_compilation_cache", True)
    jax.config.update("jax_compilation_cache_dir", str(path))
    if "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS" not in os.environ:
        jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_TIME_S)
    compilation_cache.reset_cache()
    return path
