"""Reading the TOML files a user names, bounded before anything is parsed.

A mission, a fleet file, the colours file a mission names (``colors = "FILE"``) and the
layout ``rhtl vision calibrate`` reads are all TOML the user points at; so is anything an
attacker can put a path to. Each goes through here, once:

* :func:`read_text_at_most` reads at most ``limit + 1`` bytes, so ``/dev/zero`` or a FIFO
  that never ends is refused after 1 MiB instead of being read until memory runs out
  (issue 13: ``rhtl run /dev/zero`` once grew to 7.6 GB, because the fleet loader read the
  file with ``Path.read_text`` beside the bounded mission loader).
* :func:`parse_toml` refuses text above the same size, turns a syntax error and the
  parser's own ``RecursionError`` into :class:`MissionError`, and refuses documents
  nested deeper than :data:`MAX_NESTING` tables and arrays.
* :func:`read_toml_file` is both, with the file named in every error.

Grid and window limits are the mission parser's (:mod:`rhtl.mission`); this module only
guards the door.
"""

from __future__ import annotations

import errno
import sys
from pathlib import Path
from typing import Any

from rhtl.mission_fields import MissionError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

__all__ = [
    "MAX_MISSION_BYTES",
    "MAX_NESTING",
    "FileTooLargeError",
    "parse_toml",
    "read_mission_text",
    "read_text_at_most",
    "read_toml_file",
]

MAX_MISSION_BYTES = 1 << 20  # a mission is a few kB; /dev/zero must not be read to the end
MAX_NESTING = 8  # TOML tables and arrays inside each other


class FileTooLargeError(OSError):
    """A file is longer than its reader's limit (an ``OSError``, errno ``EFBIG``)."""

    def __init__(self, path: Path, limit: int) -> None:
        super().__init__(errno.EFBIG, f"larger than {limit} bytes", str(path))
        self.limit = limit


def read_text_at_most(path: str | Path, limit: int) -> str:
    """The UTF-8 text of ``path`` if it holds at most ``limit`` bytes.

    Raises :class:`FileTooLargeError` past the limit (having read ``limit + 1`` bytes, never
    more), ``FileNotFoundError``/``OSError`` if it cannot be read and ``UnicodeDecodeError``
    if it is not UTF-8."""
    p = Path(path)
    with open(p, "rb") as f:
        raw = f.read(limit + 1)
    if len(raw) > limit:
        raise FileTooLargeError(p, limit)
    return raw.decode("utf-8")


def read_mission_text(path: str | Path, what: str = "mission file") -> str:
    """The text of a mission-like TOML file; every failure a :class:`MissionError` naming
    the file (``larger than 1048576 bytes: not a mission file``, ``no such file``)."""
    p = Path(path)
    try:
        return read_text_at_most(p, MAX_MISSION_BYTES)
    except FileTooLargeError:
        raise MissionError(
            str(p), "", f"larger than {MAX_MISSION_BYTES} bytes: not a {what}"
        ) from None
    except FileNotFoundError:
        raise MissionError(str(p), "", "no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise MissionError(str(p), "", f"cannot read the file ({exc})") from None


def parse_toml(text: str, source: str) -> dict[str, Any]:
    """The TOML document in ``text``; a :class:`MissionError` naming ``source`` if it is too
    long, not TOML, or nested deeper than :data:`MAX_NESTING` (naming the key path)."""
    if len(text) > MAX_MISSION_BYTES:
        raise MissionError(source, "", f"larger than {MAX_MISSION_BYTES} bytes: not a mission")
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise MissionError(source, "", f"not valid TOML ({exc})") from None
    except RecursionError:
        raise MissionError(source, "", f"nested more than {MAX_NESTING} levels deep") from None
    where = too_deep(doc, MAX_NESTING)
    if where is not None:
        raise MissionError(source, where, f"nested more than {MAX_NESTING} levels deep")
    return doc


def read_toml_file(path: str | Path, what: str = "mission file") -> dict[str, Any]:
    """:func:`read_mission_text` then :func:`parse_toml`, the file named in every error."""
    return parse_toml(read_mission_text(path, what), str(path))


def too_deep(value: Any, budget: int, path: str = "") -> str | None:
    """The key path of the first value nested deeper than ``budget``, or None."""
    if isinstance(value, dict):
        items: Any = ((f"{path}.{k}" if path else str(k), v) for k, v in value.items())
    elif isinstance(value, list):
        items = ((f"{path}[{i}]", v) for i, v in enumerate(value))
    else:
        return None
    if budget <= 0:
        return path or "(top)"
    for p, v in items:
        found = too_deep(v, budget - 1, p)
        if found is not None:
            return found
    return None
