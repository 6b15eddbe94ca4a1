"""The error type for bad input from outside the program.

``InputError`` (a ValueError) is raised for a file, an option, a field of a scenario or a network
port that cannot be used; its message names the file (and the frame, line or field) or the option
or port, and says what is wrong. The command line prints it on one line and exits with code 2
(``moca-drake ... --debug`` shows the traceback); any other exception is a fault of the program.
``CheckPositive`` is the configs' check of their positive fields (a ValueError naming the field).
"""


class InputError(ValueError):
    """Bad input from outside the program (a file, option, field or port); the message names it."""


def CheckPositive(config, names) -> None:
    """Raises ValueError naming ``type(config).<name>`` for the first of ``names`` whose value is
    not a positive finite number (the configs' own check of their fields)."""
    import math

    for name in names:
        value = getattr(config, name)
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
            raise ValueError(f"{type(config).__name__}.{name} must be positive and finite, got {value}.")
