"""The project's error for bad input: the CLI prints its message, one line, and exits non-zero.

Anything else that escapes a stage is a bug and keeps its traceback.
"""


class UserError(Exception):
    """A problem with the user's inputs (parameters, files, data), explained in one line."""
