"""The project's own error type.

Every error a user can cause by bad input (a malformed skill file, scene, trajectory or weights
file, an unknown name, a missing part) is a :class:`CpmError`. The command line prints it and
exits 1; any other exception is a bug.
"""

from __future__ import annotations


class CpmError(Exception):
    """An error caused by the user's input, printed without a traceback.

    Subclasses may override :meth:`render` to print richer context (for example the source line
    and a caret under the offending column).
    """

    def render(self) -> str:
        """Return the full human-readable message."""
        return str(self)
