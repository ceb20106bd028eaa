"""User-facing errors.

A :class:`UserError` is a mistake in what the user gave us (a recipe, an override, a file to
replay).  The CLI prints its one-line message and exits with code 2, without a traceback.
Everything else is a bug and keeps its traceback.
"""
from __future__ import annotations


class UserError(Exception):
    """A mistake in user input.

    The message names *where* (file and dotted key), *what* (the value given) and *what is
    allowed*, so the user can fix it without reading code.
    """

    def __init__(self, message: str, *, file: str | None = None, key: str | None = None,
                 value=None, allowed: str | None = None):
        parts = []
        if file:
            parts.append(str(file))
        if key:
            parts.append(f"key '{key}'")
        where = ": ".join(parts)
        text = message
        if value is not None:
            text += f" (got {value!r})"
        if allowed:
            text += f"; allowed: {allowed}"
        super().__init__(f"{where}: {text}" if where else text)
        self.file, self.key, self.value, self.allowed = file, key, value, allowed


class UnstableTimeStep(UserError):
    """An explicit time step above the stability limit."""


class RunInterrupted(KeyboardInterrupt):
    """A run stopped by Ctrl-C or SIGTERM before it could compute anything (during the kernel
    compile).  The CLI prints its one line and exits with code 130, without a traceback.  (A
    KeyboardInterrupt, so that callers that catch Ctrl-C keep doing so.)"""
