"""Argument checking at the command line's edge: the parser class and the value types every command uses.

A bad value is a usage error (exit 2) naming the option and what it expects, before anything loads.
"""

from __future__ import annotations

import argparse
import difflib
import re
import sys

MAX_SAMPLES = 1000
"""Upper bound of ``run --samples``: K samples are sampled as one batch, so memory grows with K."""

MAX_SEED = 2**32 - 1
"""NumPy and torch seeds are unsigned 32-bit numbers."""


class CpmArgumentParser(argparse.ArgumentParser):
    """argparse with no prefix matching of long options and a did-you-mean for subcommands.

    ``allow_abbrev=False``: ``--scen x`` is an error, not a silent ``--scene``. Subparsers made
    from this parser are of this class too (argparse uses the parent's type).
    """

    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)

    def error(self, message: str):
        """Print usage and the message, with the closest subcommand when one was mistyped; exit 2."""
        choice = re.search(r"invalid choice: '([^']*)' \(choose from (.*)\)", message)
        if choice:
            word, known = choice.group(1), re.findall(r"'([^']*)'", choice.group(2))
            close = difflib.get_close_matches(word, known, n=1, cutoff=0.5)
            if close:
                message = f"{message}; did you mean '{close[0]}'?"
        self.print_usage(sys.stderr)
        self.exit(2, f"{self.prog}: error: {message}\n")


def int_range(low: int, high: int | None = None):
    """An argparse type: an integer in ``[low, high]`` (``high=None``: no upper bound)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < low or (high is not None and value > high):
            bound = f"between {low} and {high}" if high is not None else f"at least {low}"
            raise argparse.ArgumentTypeError(f"must be {bound}, got {value}")
        return value

    parse.__name__ = "integer"  # argparse names the type in some messages
    return parse


positive_int = int_range(1)
"""An integer >= 1 (counts: samples, steps, threads, workers)."""

non_negative_int = int_range(0)
"""An integer >= 0 (an index, an optional count where 0 means none)."""

seed_int = int_range(0, MAX_SEED)
"""A random seed: 0 to 2**32 - 1."""

samples_int = int_range(1, MAX_SAMPLES)
"""``--samples``: 1 to :data:`MAX_SAMPLES`."""
