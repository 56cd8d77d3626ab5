"""One-line argument errors for every ``rhtl`` command.

argparse prints the whole usage block before its error (4 to 11 lines here); the README
promises one line. :class:`OneLineParser` prints ``PROG: message (PROG --help for usage)``
and exits 2 as argparse does, so a command's handling of ``SystemExit`` is unchanged.
Sub-parsers inherit the class (argparse makes them with ``type(parent)``).
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path


class OneLineParser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: {message} ({self.prog} --help for usage)\n")


def unwritable(path: str | os.PathLike[str]) -> str:
    """Why a file cannot be written at ``path`` (checked before any work starts), or an
    empty string: the directory must exist and be writable, the path not be a directory."""
    p = Path(path)
    parent = p.parent if str(p.parent) else Path(".")
    if p.is_dir():
        return "is a directory (expected a file name)"
    if not parent.is_dir():
        return f"no such directory {parent}"
    if not os.access(parent, os.W_OK | os.X_OK):
        return f"directory {parent} is not writable"
    if p.exists() and not os.access(p, os.W_OK):
        return "the file exists and is not writable"
    return ""
