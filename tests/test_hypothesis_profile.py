"""The Hypothesis profile of `conftest.py`: under `CI` every run tries the same examples,
so a property-test failure in CI reproduces."""

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

TESTS = Path(__file__).parent

#: Imports conftest (which loads the profile), then records the examples one
#: property test draws.
PROGRAM = textwrap.dedent(
    """
    import json
    import sys

    sys.path.insert(0, sys.argv[1])
    import conftest  # noqa: F401  (loads the profile)
    from hypothesis import given, settings
    from hypothesis import strategies as st

    seen = []


    @settings(max_examples=20)
    @given(st.floats(-1e6, 1e6), st.integers())
    def probe(x, n):
        seen.append([x, n])


    probe()
    default = settings.default
    print(json.dumps({"derandomize": default.derandomize, "examples": seen}))
    """
)


def _draw(**env):
    environ = {k: v for k, v in os.environ.items() if k not in ("CI", "HYPOTHESIS_PROFILE")}
    r = subprocess.run(
        [sys.executable, "-c", PROGRAM, str(TESTS)],
        capture_output=True,
        text=True,
        check=True,
        env=environ | env,
        cwd=TESTS.parent,
    )
    return json.loads(r.stdout.splitlines()[-1])


def test_ci_profile_is_derandomized():
    first, second = _draw(CI="true"), _draw(CI="true")
    assert first["derandomize"] and second["derandomize"]
    assert len(first["examples"]) == 20
    assert first["examples"] == second["examples"]


def test_dev_profile_without_ci():
    assert not _draw()["derandomize"]
    assert not _draw(CI="true", HYPOTHESIS_PROFILE="dev")["derandomize"]
