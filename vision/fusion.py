"""Temporal fusion: a short per-cell vote over frames, with a bounded delay, safety first.

For every cell the fuser keeps the raw labels of the last ``window`` frames that saw it
(``unknown`` included). The reported label is:

1. an **avoidance** label as soon as one frame of the history shows it (no delay to
   appear; it goes away only after ``window`` frames without it) — so an avoidance cell
   misread as free in up to ``window - 1`` frames in a row is still reported avoided, and
   a cell showing an avoidance colour is never reported ``free`` by fusion;
2. otherwise the label holding a strict majority of the history; with no strict majority
   the previous report stands (hysteresis), or ``unknown`` if there is none.

Hence one noisy frame cannot flip a non-avoidance label, and a real change is reported
after ``window // 2 + 1`` frames (2 for the default window of 3): the delay is bounded.
A cell not seen for more than ``max_age_s`` seconds of mission time is forgotten and
reported ``unknown``. Time is the frames' ``t_s``, never the wall clock.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass, field

from rhtl.grid import Cell
from rhtl.messages import CellObservation
from vision.color_table import UNKNOWN


@dataclass
class _CellHistory:
    labels: deque[tuple[str, float]]
    last_t_s: float
    reported: str = UNKNOWN


@dataclass
class CellFusion:
    avoid: frozenset[str]
    window: int = 3
    max_age_s: float = 0.5
    _cells: dict[Cell, _CellHistory] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.window < 1:
            raise ValueError(f"fusion window {self.window}: expected >= 1 frame")
        if not self.max_age_s > 0:
            raise ValueError(f"fusion max_age_s {self.max_age_s}: expected > 0")

    def update(self, t_s: float, raw: Iterable[CellObservation]) -> None:
        """Add one frame's raw cell labels."""
        for obs in raw:
            h = self._cells.get(obs.cell)
            if h is None or t_s - h.last_t_s > self.max_age_s:
                h = _CellHistory(labels=deque(maxlen=self.window), last_t_s=t_s)
                self._cells[obs.cell] = h
            h.labels.append((obs.label, obs.confidence))
            h.last_t_s = t_s
            h.reported = self._decide(h)

    def _decide(self, h: _CellHistory) -> str:
        for label, _ in reversed(h.labels):
            if label in self.avoid:
                return label
        counts: dict[str, int] = {}
        for label, _ in h.labels:
            counts[label] = counts.get(label, 0) + 1
        best = max(counts, key=lambda k: counts[k])
        if 2 * counts[best] > len(h.labels):
            return best
        return h.reported

    def fused(self, t_s: float, cells: Iterable[Cell]) -> tuple[CellObservation, ...]:
        """The fused label of each of ``cells`` at time ``t_s`` (``unknown`` when never
        seen or not seen for ``max_age_s``). Confidence: the share of the history that
        agrees with the label, times their mean raw confidence."""
        out = []
        for cell in cells:
            h = self._cells.get(cell)
            if h is None or t_s - h.last_t_s > self.max_age_s:
                out.append(CellObservation(cell=cell, label=UNKNOWN, confidence=0.0))
                continue
            agree = [c for lab, c in h.labels if lab == h.reported]
            conf = (len(agree) / len(h.labels)) * (sum(agree) / len(agree)) if agree else 0.0
            out.append(CellObservation(cell=cell, label=h.reported, confidence=conf))
        return tuple(out)

    def forget_older_than(self, t_s: float) -> None:
        """Drop the history of cells last seen before ``t_s - max_age_s``."""
        stale = [c for c, h in self._cells.items() if t_s - h.last_t_s > self.max_age_s]
        for c in stale:
            del self._cells[c]
