"""The error raised for bad input (base module, importable from every layer).

Constructors and entry points validate what a user gives them (a polygon, a
coefficient, a scenario file, a recording, a command-line option) once, outside
`jit`, and raise `InputError` with a one-line message that names the argument, says
what is wrong and what would be accepted. `ScenarioError`, `RecordingError` and the
CLI's own option errors are subclasses.

`InputError` subclasses `ValueError`, so `except ValueError` still catches it. The
`pushjax` command prints an `InputError` as one line and exits with code 2; any
other exception is a bug and shows its traceback.
"""

__all__ = ["InputError"]


class InputError(ValueError):
    """Bad input that the caller can fix; the message is one line that says how.

    Raised once, at construction and outside `jit`, by every validator of user input
    (polygons, pushes, scenario files, recordings, options). It subclasses
    `ValueError`, so `except ValueError` still catches it.
    """
