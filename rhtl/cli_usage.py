"""One-line argument errors for every ``rhtl`` command.

argparse prints the whole usage block before its error (4 to 11 lines here); the README
promises one line. :class:`OneLineParser` prints ``PROG: message (PROG --help for usage)``
and exits 2 as argparse does, so a command's handling of ``SystemExit`` is unchanged.
Sub-parsers inherit the class (argparse makes them with ``type(parent)``).
:func:`did_you_mean` is the one spelling suggestion (commands, propositions).
"""

from __future__ import annotations

import argparse
import difflib
from collections.abc import Iterable


class OneLineParser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: {message} ({self.prog} --help for usage)\n")


def did_you_mean(word: str, choices: Iterable[str]) -> str:
    """`` (did you mean 'x'?)`` for the closest of ``choices``, or an empty string."""
    close = difflib.get_close_matches(word, list(choices), n=1, cutoff=0.6)
    return f" (did you mean '{close[0]}'?)" if close else ""
