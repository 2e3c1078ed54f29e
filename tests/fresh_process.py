"""A test's snippet run in a fresh Python process, with a given number of CPU devices.

JAX fixes its devices when it starts, so a test that compares a run on several devices
with the one in the test process runs the other in a new process. The snippet imports
its test module by name (`sys.path.insert(0, tests_dir)`, `tests_dir` given as
`{tests!r}`) to reuse its setup, and prints its result as JSON on its last line.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

TESTS = str(Path(__file__).parent)


def run_json(code: str, devices: int, timeout: float = 900) -> dict:
    """Run `code.format(tests=TESTS)` with `python -c` on `devices` host CPU devices
    (XLA's flag, after the parent's XLA flags, so that the runs differ only in the
    device count) and return the JSON object of its last line of output. A non-zero
    exit fails the test with the end of its stderr."""
    flags = f"{os.environ.get('XLA_FLAGS', '')} --xla_force_host_platform_device_count={devices}"
    env = dict(os.environ, XLA_FLAGS=flags.strip())
    out = subprocess.run(
        [sys.executable, "-c", code.format(tests=TESTS)],
        cwd=Path(TESTS).parent,  # on the path, for the test modules' `tests.` imports
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])
