"""The one exception type the CLI turns into a one-line message and a non-zero exit code."""


class GazedriveError(Exception):
    """A problem with the user's input or files, described in words a user can act on.

    The message names the file (and field or line where there is one) and what was expected.
    The CLI prints it as a single line instead of a traceback.
    """
