"""Scenario files: one push described in TOML (cm, s, degrees).

```toml
[object]
vertices = [[x, y], ...]      # simple polygon, either orientation
contact_edge = 0              # edge from vertices[k] to vertices[k+1], in the order given
mass = 100.0                  # grams, optional (default 100): forces are reported in dyn
[finger]
radius = 1.0
[friction]
support = 0.3                 # μ
contact = 0.0                 # μ_c: 0 = frictionless, "inf" = rolling only
gravity = 981.0               # optional (default 981)
pressure = 0.0                # optional support pressure β in [0, 1] (default 0, uniform):
                              # the share of the weight on point supports at the vertices
[push]
velocity = [0.0, 5.0]         # finger velocity at t = 0, world frame, cm/s
acceleration = [[0.5, 0.0, 10.0]]   # optional segments [duration, ax, ay]; zero afterwards
duration = 1.5
[initial]
contact = 0.7                 # u₀, cm
normal_angle = 90.0           # direction of n (finger centre → contact), world frame, deg
finger_position = [0.0, 0.0]  # optional, cm
velocity = [0.0, 5.0]         # optional object centroid velocity, cm/s (default: the finger's)
omega = 0.0                   # optional object angular velocity, deg/s (default 0)
```

`load_scenario` parses with `tomllib` and validates everything once. Every problem
raises `ScenarioError` with one line naming the file, the key and what is wrong.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .._errors import InputError
from .._model import Push, PushSystem, initial_state
from .._types import Array

__all__ = ["ScenarioError", "load_object", "load_scenario"]


class ScenarioError(InputError):
    """An invalid scenario file; the message is one line, naming the file and the key."""


_SCHEMA: dict[str, dict[str, bool]] = {  # section -> key -> required
    "object": {"vertices": True, "contact_edge": True, "mass": False},
    "finger": {"radius": True},
    "friction": {"support": True, "contact": True, "gravity": False, "pressure": False},
    "push": {"velocity": True, "acceleration": False, "duration": True},
    "initial": {
        "contact": True,
        "normal_angle": True,
        "finger_position": False,
        "velocity": False,
        "omega": False,
    },
}


@dataclass(frozen=True)
class Scenario:
    """A validated scenario: the system, the push, the initial state and the duration."""

    system: PushSystem
    push: Push
    state0: Array
    duration: float
    source: str
    data: dict[str, Any]


def _is_number(x) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool)


def _check_type(value, kind: str, key: str) -> None:
    ok = {
        "number": _is_number(value),
        "integer": isinstance(value, int) and not isinstance(value, bool),
        "pair": isinstance(value, list) and len(value) == 2 and all(map(_is_number, value)),
        "pairs": isinstance(value, list)
        and all(isinstance(p, list) and len(p) == 2 and all(map(_is_number, p)) for p in value),
        "triples": isinstance(value, list)
        and all(isinstance(p, list) and len(p) == 3 and all(map(_is_number, p)) for p in value),
        "mu_c": _is_number(value) or (isinstance(value, str) and value.strip().lower() == "inf"),
    }[kind]
    if not ok:
        expected = {
            "number": "a number",
            "integer": "an integer",
            "pair": "a pair of numbers [x, y]",
            "pairs": "a list of [x, y] pairs",
            "triples": "a list of [duration, ax, ay] rows",
            "mu_c": 'a number or "inf"',
        }[kind]
        raise ScenarioError(f"{key}: must be {expected}, got {value!r}")


_TYPES = {
    "object.vertices": "pairs",
    "object.contact_edge": "integer",
    "object.mass": "number",
    "finger.radius": "number",
    "friction.support": "number",
    "friction.contact": "mu_c",
    "friction.gravity": "number",
    "friction.pressure": "number",
    "push.velocity": "pair",
    "push.acceleration": "triples",
    "push.duration": "number",
    "initial.contact": "number",
    "initial.normal_angle": "number",
    "initial.finger_position": "pair",
    "initial.velocity": "pair",
    "initial.omega": "number",
}


def parse_scenario(data: dict[str, Any], source: str = "<scenario>") -> Scenario:
    """Validate a scenario already parsed into a dict (see the module docstring)."""
    return _parse_from(data, source)


def _parse_from(data: dict[str, Any], source: str, object_only: bool = False):
    """`_parse`, with its errors prefixed by `source` (one line)."""
    try:
        return _parse(data, object_only)
    except InputError as e:  # ours, or the constructors', which name their key
        raise ScenarioError(f"{source}: {e}") from e


#: The sections that describe the object, the finger and the friction (what
#: `pushjax estimate` needs: its push and initial contact come from the recording).
OBJECT_SECTIONS = ("object", "finger", "friction")


def _parse(data: dict[str, Any], object_only: bool = False) -> Scenario | PushSystem:
    for section in data:
        if section not in _SCHEMA:
            raise ScenarioError(
                f"[{section}]: unknown section (expected one of {', '.join(_SCHEMA)})"
            )
    for section, keys in _SCHEMA.items():
        table = data.get(section)
        if table is None and object_only and section not in OBJECT_SECTIONS:
            continue
        if table is None:
            raise ScenarioError(f"[{section}]: missing section")
        if not isinstance(table, dict):
            raise ScenarioError(f"[{section}]: must be a table")
        for key in table:
            if key not in keys:
                raise ScenarioError(
                    f"{section}.{key}: unknown key (expected one of {', '.join(keys)})"
                )
        for key, required in keys.items():
            if required and key not in table:
                raise ScenarioError(f"{section}.{key}: missing required key")
            if key in table:
                _check_type(table[key], _TYPES[f"{section}.{key}"], f"{section}.{key}")
    obj, fin, fr = (data[s] for s in OBJECT_SECTIONS)
    contact_mu = fr["contact"]
    if isinstance(contact_mu, str):
        contact_mu = math.inf
    system = PushSystem(
        obj["vertices"],
        edge=obj["contact_edge"],
        finger_radius=fin["radius"],
        support_mu=fr["support"],
        contact_mu=contact_mu,
        gravity=fr.get("gravity", 981.0),
        mass=obj.get("mass", 100.0),
        support_pressure=fr.get("pressure", 0.0),
    )
    if object_only:
        return system
    push_t, ini = data["push"], data["initial"]
    duration = float(push_t["duration"])
    if not math.isfinite(duration) or duration <= 0:
        raise ScenarioError(f"push.duration: must be finite and > 0, got {duration}")
    push = Push(
        push_t["velocity"],
        push_t.get("acceleration", []),
        position=ini.get("finger_position", [0.0, 0.0]),
        where="push",
    )
    state0 = initial_state(
        system,
        push,
        contact=ini["contact"],
        normal_angle=math.radians(ini["normal_angle"]),
        velocity=ini.get("velocity"),
        omega=math.radians(ini.get("omega", 0.0)),
    )
    return Scenario(system, push, state0, duration, "", data)


def _read_toml(path: Path) -> dict[str, Any]:
    """The TOML file at `path` as a dict; raises `ScenarioError` (one line)."""
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise ScenarioError(f"{path}: cannot read scenario file ({e.strerror})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"{path}: not valid TOML ({e})") from None


def load_object(path) -> PushSystem:
    """The `PushSystem` of a scenario file whose `[push]` and `[initial]` are optional
    (checked if present); raises `ScenarioError` (one line)."""
    path = Path(path)
    return _parse_from(_read_toml(path), str(path), object_only=True)


def load_scenario(path) -> Scenario:
    """Read and validate a scenario TOML file; raises `ScenarioError` (one line)."""
    path = Path(path)
    data = _read_toml(path)
    scenario = parse_scenario(data, str(path))
    return Scenario(
        scenario.system, scenario.push, scenario.state0, scenario.duration, str(path), data
    )
