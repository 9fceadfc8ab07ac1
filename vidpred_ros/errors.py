"""The one error type the library raises for bad input.

Callers (the CLI, the ROS node) catch ``InputError`` and turn its message into a
user-facing answer; every message names the offending argument and its value.
"""


class InputError(ValueError):
    """An argument, file or message field has a wrong value, shape, dtype or name."""
