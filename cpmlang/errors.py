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


def did_you_mean(word: object, known, *, what: str = "known", count: int = 1, cutoff: float = 0.6) -> str:
    """The hint after an unknown name: ``did you mean 'ddpm'?`` for the closest known names (up
    to ``count``), else ``<what>: a, b, c`` listing them all (sorted as given).

    The one did-you-mean of the project (the language adds case slips on top, ``lang.errors``).
    """
    import difflib

    known = list(known)
    close = difflib.get_close_matches(str(word), known, n=count, cutoff=cutoff)
    if close:
        return "did you mean " + " or ".join(f"'{name}'" for name in close) + "?"
    return f"{what}: {', '.join(known)}" if known else f"there are no {what} names"
