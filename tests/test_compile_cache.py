"""The command line's persistent compilation cache: a second run loads what the first
compiled, and `PUSHJAX_NO_CACHE=1` writes nothing.

The CLI runs as the console script does (`_pushjax_cli.main`, which sets
`EQX_ON_ERROR=nan` before pushjax is imported), each run in a fresh process. JAX's own
monitoring events count the persistent-cache hits, so nothing here is timed.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import tomllib
from pathlib import Path

import pytest

from pushjax._cli._cache import cache_directory

ROOT = Path(__file__).resolve().parent.parent

SCENARIO = textwrap.dedent(
    """
    [object]
    vertices = [[0, 0], [6, 0], [7, 2.5], [5.5, 5], [2.5, 5.5], [-0.5, 4], [-1, 1.5]]
    contact_edge = 0
    [finger]
    radius = 1.0
    [friction]
    support = 0.3
    contact = "inf"
    [push]
    velocity = [0.0, 5.0]
    acceleration = [[0.5, 0.0, 10.0]]
    duration = 0.6
    [initial]
    contact = 0.7
    normal_angle = 90.0
    """
)

# The console script, with a listener counting JAX's persistent-cache hits (printed
# last on stderr).
RUN = textwrap.dedent(
    """
    import atexit, sys
    import jax.monitoring
    hits = []
    jax.monitoring.register_event_listener(
        lambda event, **kw: hits.append(event) if event.endswith("/cache_hits") else None
    )
    atexit.register(lambda: print(f"cache_hits={len(hits)}", file=sys.stderr))
    import _pushjax_cli
    sys.exit(_pushjax_cli.main())
    """
)


def _cli(tmp_path, cache: Path, **env) -> tuple[dict, int]:
    """`pushjax simulate scenario --json` in a fresh process: (its JSON, cache hits)."""
    scenario = tmp_path / "push.toml"
    scenario.write_text(SCENARIO)
    base = {
        k: v
        for k, v in os.environ.items()
        if not k.startswith(("PUSHJAX_", "EQX_", "JAX_COMPILATION_CACHE", "JAX_PERSISTENT"))
    }
    proc = subprocess.run(
        [sys.executable, "-c", RUN, "simulate", str(scenario), "--json"],
        env={**base, "PUSHJAX_CACHE_DIR": str(cache), **env},
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    hits = int(proc.stderr.rstrip().rpartition("cache_hits=")[2])
    return json.loads(proc.stdout), hits


def _entries(cache: Path) -> set[str]:
    return {p.name for p in cache.iterdir()} if cache.exists() else set()


@pytest.mark.slow
def test_a_second_run_loads_the_first_runs_programs(tmp_path):
    cache = tmp_path / "cache"
    first, hits = _cli(tmp_path, cache)
    written = _entries(cache)
    assert hits == 0
    # The simulation's program (several seconds to compile) is written; the small
    # programs (below the minimum compile time) are not.
    assert any(name.startswith("jit__simulate-") for name in written), written
    second, hits = _cli(tmp_path, cache)
    assert hits == len(written), "every cached program is loaded, none compiled again"
    assert _entries(cache) == written
    assert second == first


@pytest.mark.slow
def test_no_cache_writes_nothing(tmp_path):
    cache = tmp_path / "cache"
    _, hits = _cli(tmp_path, cache, PUSHJAX_NO_CACHE="1")
    assert hits == 0 and not _entries(cache)


def test_the_cache_directory_follows_the_environment(monkeypatch, tmp_path):
    for name in ("PUSHJAX_CACHE_DIR", "JAX_COMPILATION_CACHE_DIR", "XDG_CACHE_HOME"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert cache_directory() == tmp_path / "home" / ".cache" / "pushjax" / "jax"
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_directory() == tmp_path / "xdg" / "pushjax" / "jax"
    monkeypatch.setenv("JAX_COMPILATION_CACHE_DIR", str(tmp_path / "jax"))
    assert cache_directory() == tmp_path / "jax"  # the user's own JAX setting
    monkeypatch.setenv("PUSHJAX_CACHE_DIR", str(tmp_path / "ours"))
    assert cache_directory() == tmp_path / "ours"


def test_the_console_script_is_the_entry_that_sets_eqx_on_error():
    scripts = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    assert scripts == {"pushjax": "_pushjax_cli:main"}


def test_configure_xla_adds_the_flag_once_and_leaves_a_users_choice(monkeypatch):
    """The console script's XLA flag: added on the checked jaxlib, after the user's own
    flags; never over a user's own setting of it, nor with `PUSHJAX_XLA_DEFAULTS=1`,
    nor on a jaxlib where it was not checked (XLA aborts on a flag it does not know)."""
    import importlib.metadata

    import _pushjax_cli

    flag = _pushjax_cli.FAST_COMPILE_FLAG
    monkeypatch.delenv("PUSHJAX_XLA_DEFAULTS", raising=False)
    monkeypatch.setattr(importlib.metadata, "version", lambda name: "0.10.2")
    monkeypatch.setenv("XLA_FLAGS", "--xla_force_host_platform_device_count=2")
    assert _pushjax_cli.configure_xla()
    assert os.environ["XLA_FLAGS"] == f"--xla_force_host_platform_device_count=2 {flag}"
    assert not _pushjax_cli.configure_xla()  # once
    assert os.environ["XLA_FLAGS"].count("xla_cpu_use_fusion_emitters") == 1
    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_use_fusion_emitters=true")
    assert not _pushjax_cli.configure_xla()
    assert os.environ["XLA_FLAGS"] == "--xla_cpu_use_fusion_emitters=true"
    monkeypatch.delenv("XLA_FLAGS")
    monkeypatch.setenv("PUSHJAX_XLA_DEFAULTS", "1")
    assert not _pushjax_cli.configure_xla() and "XLA_FLAGS" not in os.environ
    monkeypatch.delenv("PUSHJAX_XLA_DEFAULTS")
    monkeypatch.setattr(importlib.metadata, "version", lambda name: "0.11.0")
    assert not _pushjax_cli.configure_xla() and "XLA_FLAGS" not in os.environ
    monkeypatch.setattr(importlib.metadata, "version", lambda name: "0.10.0")
    assert _pushjax_cli.configure_xla() and os.environ["XLA_FLAGS"] == flag


def test_add_xla_flag_appends_once_and_leaves_a_users_setting(monkeypatch):
    """`add_xla_flag` (`configure_xla`'s): appended
    after the user's flags, once; never over the user's own value of the same flag,
    nor on a jaxlib where the flags were not checked."""
    import importlib.metadata

    import _pushjax_cli

    flag = "--xla_backend_optimization_level=0"
    monkeypatch.setattr(importlib.metadata, "version", lambda name: "0.10.2")
    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_use_fusion_emitters=false")
    assert _pushjax_cli.add_xla_flag(flag)
    assert os.environ["XLA_FLAGS"] == f"--xla_cpu_use_fusion_emitters=false {flag}"
    assert not _pushjax_cli.add_xla_flag(flag)
    assert os.environ["XLA_FLAGS"].count("optimization_level") == 1
    monkeypatch.setenv("XLA_FLAGS", "--xla_backend_optimization_level=2")
    assert not _pushjax_cli.add_xla_flag(flag)
    assert os.environ["XLA_FLAGS"] == "--xla_backend_optimization_level=2"
    monkeypatch.delenv("XLA_FLAGS")
    monkeypatch.setattr(importlib.metadata, "version", lambda name: "0.11.0")
    assert not _pushjax_cli.add_xla_flag(flag) and "XLA_FLAGS" not in os.environ
