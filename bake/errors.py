"""User-facing errors: each names the file, the key and the problem.

The command-line entry points catch these and print them without a traceback; anything
else escaping is a bug in this package, not the user's input.
"""


class BakeError(Exception):
    """Base of every error caused by the user's input rather than by this package."""


class SceneError(BakeError):
    """A scene file (or a file it names) is missing, malformed or inconsistent."""

    def __init__(self, problem: str, file=None, key: str | None = None):
        self.file, self.key, self.problem = file, key, problem
        where = str(file) if file is not None else "<scene>"
        if key:
            where += f": [{key}]"
        super().__init__(f"{where}: {problem}")


class CacheError(BakeError):
    """A cache file is truncated, corrupted, of another version, or not a cache at all."""

    def __init__(self, problem: str, file=None):
        self.file, self.problem = file, problem
        super().__init__(f"{file if file is not None else '<cache>'}: {problem}")


def user_error_message(e: BaseException) -> str | None:
    """The one-line message a command prints for a user's mistake, or None for a bug.

    User mistakes are `BakeError`s (bad scene, damaged cache, bad argument) and `OSError`s
    on files the user named (an output that cannot be written, a full disk)."""
    if isinstance(e, BakeError):
        return str(e)
    if isinstance(e, OSError):
        return f"{e.filename or ''}: {e.strerror or e}"
    return None
