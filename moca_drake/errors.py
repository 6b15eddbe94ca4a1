"""The error type for bad input from outside the program.

``InputError`` (a ValueError) is raised for a file, an option, a field of a scenario or a network
port that cannot be used; its message names the file (and the frame, line or field) or the option
or port, and says what is wrong. The command line prints it on one line and exits with code 2
(``moca-drake ... --debug`` shows the traceback); any other exception is a fault of the program.
"""


class InputError(ValueError):
    """Bad input from outside the program (a file, option, field or port); the message names it."""
