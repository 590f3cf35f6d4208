"""The one exception type for bad input: the CLI turns it into one line and exit code 2, the node into a
throttled warning and a dropped frame."""


class InputError(ValueError):
    """Bad user input (a file, an argument, a message); the message is one line naming the problem."""
