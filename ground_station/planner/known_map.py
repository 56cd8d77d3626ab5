"""Cell distances for the planner: the paper's Manhattan distance, and the adaptive mode's
shortest paths on the map the vehicle has come to know.

Design decisions:

* :class:`ManhattanDistance` is the paper's metric (Sec. IV-A for ``w_T``, Alg. 3 line 15
  for ``d_cell``). It never changes.
* :class:`KnownMap` is the adaptive mode's memory. It remembers every cell it has seen
  holding an avoidance request (the latest observation of a cell wins, so a cell later
  seen free is forgotten; a cell reported "unknown" keeps what was known). Distances are
  shortest paths on unit-weight 4-connected moves in which remembered avoidance cells are
  blocked, unknown cells are free, and the static cells other than the target are
  *terminals*: a path may end there but not pass through (the paper's rule for ``w_T``:
  "the shortest path ... that does not go through any other cell in Q_T").
* One BFS distance field per static cell (the only targets ever asked for), stored as a
  flat list indexed ``y * width + x``. Newly blocked cells are handled by a decremental
  repair: the cells whose every BFS parent was lost are found layer by layer and only they
  are recomputed (from their unaffected neighbours), so an update costs the size of the
  "shadow" of the new obstacle, not the grid. A cell seen free again (rare) rebuilds
  the fields it touches.
* Pure: no I/O, no clocks. ``version`` counts the changes that altered any distance, so
  callers can cache what they derive from it.
"""

from __future__ import annotations

import heapq
from collections.abc import Iterable, Sequence

from rhtl.grid import Cell

INF = float("inf")
_UNREACHED = 1 << 30


def manhattan(a: Cell, b: Cell) -> int:
    return abs(a[0] - b[0]) + abs(a[1] - b[1])


class ManhattanDistance:
    """The paper's metric: Manhattan distance, blind to obstacles."""

    version = 0

    def distance(self, src: Cell, dst: Cell) -> float:
        return float(abs(src[0] - dst[0]) + abs(src[1] - dst[1]))

    def distances(self, srcs: Sequence[Cell], dst: Cell) -> list[float]:
        dx, dy = dst
        return [float(abs(x - dx) + abs(y - dy)) for x, y in srcs]

    def observe(self, avoid_cells: Iterable[Cell], seen_cells: Iterable[Cell]) -> bool:
        """The paper's planner learns nothing; returns False (no distance changed)."""
        return False


class KnownMap:
    """Shortest-path distances to the static cells on the known map (adaptive mode)."""

    def __init__(self, size: tuple[int, int], terminals: Sequence[Cell]) -> None:
        self.width, self.height = size
        self.terminals = tuple(dict.fromkeys(terminals))
        n = self.width * self.height
        self._stop = bytearray(n)
        for c in self.terminals:
            self._stop[self._index(c)] = 1
        self._blocked = bytearray(n)
        self._nbrs: list[tuple[int, ...]] = [self._neighbours(i) for i in range(n)]
        self._fields: dict[Cell, list[int]] = {t: self._bfs(t) for t in self.terminals}
        self.version = 0
        self._avoid: set[Cell] = set()

    # -- queries
    @property
    def avoid_cells(self) -> frozenset[Cell]:
        """The cells currently remembered as holding an avoidance request."""
        return frozenset(self._avoid)

    def distance(self, src: Cell, dst: Cell) -> float:
        """Shortest known-map path length from ``src`` to the static cell ``dst``
        (``inf`` if none). ``dst`` must be one of the terminals."""
        field = self._fields[dst]
        if not (0 <= src[0] < self.width and 0 <= src[1] < self.height):
            return INF
        d = field[src[1] * self.width + src[0]]
        return INF if d >= _UNREACHED else float(d)

    def distances(self, srcs: Sequence[Cell], dst: Cell) -> list[float]:
        """:meth:`distance` from each of ``srcs`` (cells of the grid) to ``dst``."""
        field, w = self._fields[dst], self.width
        out = []
        for x, y in srcs:
            d = field[y * w + x]
            out.append(INF if d >= _UNREACHED else float(d))
        return out

    # -- updates
    def observe(self, avoid_cells: Iterable[Cell], seen_cells: Iterable[Cell]) -> bool:
        """Record one sensing: ``avoid_cells`` hold an avoidance request now, the other
        ``seen_cells`` were seen without one. Returns True when some distance changed."""
        avoid = set(avoid_cells)
        newly_blocked = [c for c in avoid if c not in self._avoid and self._index_ok(c)]
        newly_free = [c for c in seen_cells if c in self._avoid and c not in avoid]
        if not newly_blocked and not newly_free:
            return False
        for c in newly_free:
            self._avoid.discard(c)
            self._blocked[self._index(c)] = 0
        for c in newly_blocked:
            if self._stop[self._index(c)]:
                continue  # a static cell is never blocked by a (misreported) dynamic request
            self._avoid.add(c)
            self._blocked[self._index(c)] = 1
        changed = False
        for t, field in self._fields.items():
            if newly_free and self._freed_matters(field, newly_free, t):
                self._fields[t] = self._bfs(t)
                changed = True
            elif newly_blocked and self._repair_after_blocking(field, newly_blocked, t):
                changed = True
        if changed:
            self.version += 1
        return changed

    # -- internals
    def _index_ok(self, c: Cell) -> bool:
        return 0 <= c[0] < self.width and 0 <= c[1] < self.height

    def _index(self, c: Cell) -> int:
        return c[1] * self.width + c[0]

    def _neighbours(self, i: int) -> tuple[int, ...]:
        x, y = i % self.width, i // self.width
        out = []
        if y > 0:
            out.append(i - self.width)
        if x > 0:
            out.append(i - 1)
        if y < self.height - 1:
            out.append(i + self.width)
        if x < self.width - 1:
            out.append(i + 1)
        return tuple(out)

    def _bfs(self, target: Cell) -> list[int]:
        t = self._index(target)
        dist = [_UNREACHED] * (self.width * self.height)
        dist[t] = 0
        stop, blocked, nbrs = self._stop, self._blocked, self._nbrs
        frontier = [t]
        d = 0
        while frontier:
            d += 1
            nxt = []
            for u in frontier:
                if u != t and stop[u]:
                    continue  # other static cells end paths; they are not passed through
                for v in nbrs[u]:
                    if dist[v] == _UNREACHED and not blocked[v]:
                        dist[v] = d
                        nxt.append(v)
            frontier = nxt
        return dist

    def _expandable(self, u: int, t: int) -> bool:
        return not self._blocked[u] and (u == t or not self._stop[u])

    def _freed_matters(self, field: list[int], freed: list[Cell], target: Cell) -> bool:
        t = self._index(target)
        for c in freed:
            for v in self._nbrs[self._index(c)]:
                if field[v] < _UNREACHED and self._expandable(v, t):
                    return True
        return False

    def _repair_after_blocking(self, field: list[int], blocked: list[Cell], target: Cell) -> bool:
        """Decremental BFS repair: find the cells whose every BFS parent was blocked or is
        itself affected (in order of distance), then recompute just those from their
        unaffected neighbours. Returns True when some distance changed."""
        t = self._index(target)
        nbrs, stop, blk = self._nbrs, self._stop, self._blocked
        removed: set[int] = set()
        buckets: dict[int, list[int]] = {}
        for c in blocked:
            i = self._index(c)
            if stop[i] or field[i] >= _UNREACHED:
                continue
            removed.add(i)
            for v in nbrs[i]:
                if field[v] == field[i] + 1:
                    buckets.setdefault(field[v], []).append(v)
        if not removed:
            return False
        affected: set[int] = set()
        if buckets:
            d = min(buckets)
            while buckets:
                layer = buckets.pop(d, [])
                for v in layer:
                    if v in affected or blk[v]:
                        continue
                    dv = field[v]
                    if any(
                        field[u] == dv - 1 and u not in affected and self._expandable(u, t)
                        for u in nbrs[v]
                    ):
                        continue
                    affected.add(v)
                    if v != t and stop[v]:
                        continue  # a terminal is not passed through: nothing hangs below it
                    for w in nbrs[v]:
                        if field[w] == dv + 1:
                            buckets.setdefault(dv + 1, []).append(w)
                d += 1
        for i in removed:
            field[i] = _UNREACHED
        if not affected:
            return True  # only the blocked cells themselves lost their distance
        heap: list[tuple[int, int]] = []
        for v in affected:
            field[v] = _UNREACHED
        for v in affected:
            best = _UNREACHED
            for u in nbrs[v]:
                if u not in affected and field[u] < best and self._expandable(u, t):
                    best = field[u]
            if best < _UNREACHED:
                heap.append((best + 1, v))
        heapq.heapify(heap)
        while heap:
            dv, v = heapq.heappop(heap)
            if dv >= field[v]:
                continue
            field[v] = dv
            if v != t and stop[v]:
                continue
            for w in nbrs[v]:
                if w in affected and dv + 1 < field[w]:
                    heapq.heappush(heap, (dv + 1, w))
        return True
