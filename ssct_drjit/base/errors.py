"""One exception type for every user-facing error: the CLI prints its message on one line."""


class SSCTError(Exception):
    """A problem with the user's input (file, channel, parameter), stated in one sentence."""
