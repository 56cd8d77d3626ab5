"""The local scLTL formula φ_l of Alg. 2, and the cache of its DFAs.

Design decisions:

* Only the requests present in U (Π_U) contribute (line 3), so φ_l depends on the set of
  requests in sight, not on where they are: one DFA per distinct set, cached.
* Requests are visited in sorted order so the same set always yields the same text, and
  with it the same (cached) automaton.
* Equal priorities impose no order (the paper's test is a strict ``prio(req1) < prio(req2)``).
* The DFA comes from the temporal-logic core (``ground_station.planner.ltl.to_dfa``); this
  module never translates formulas itself. The translator is injected so the planner
  core can be tested with hand-built automata.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from collections.abc import Set as AbstractSet

from ground_station.planner.automata import Dfa

END = "end"


def local_formula(
    present: AbstractSet[str], service_priority: Mapping[str, int], avoid: Sequence[str]
) -> str:
    """Alg. 2: φ_l for the dynamic requests ``present`` in U."""
    parts = [f"(true U {END})"]
    service_set: list[str] = []
    for request in sorted(set(service_priority) | set(avoid)):
        if request not in present:
            continue
        if request in service_priority:
            service_set.append(request)
            parts.append(f"(<> {request})")
        else:
            parts.append(f"(!{request} U {END})")
    for req1 in service_set:
        for req2 in service_set:
            if req1 != req2 and service_priority[req1] < service_priority[req2]:
                parts.append(f"(!{req2} U {req1})")
    return " && ".join(parts)


def default_translator() -> Callable[[str], Dfa]:
    """The core's scLTL → DFA translator (imported lazily)."""
    from ground_station.planner.ltl import to_dfa

    return to_dfa


class LocalFormulaCache:
    """φ_l text and DFA per set of requests present, computed once each."""

    def __init__(
        self,
        service_priority: Mapping[str, int],
        avoid: Sequence[str],
        translate: Callable[[str], Dfa] | None = None,
    ) -> None:
        self.service_priority = dict(service_priority)
        self.avoid = tuple(avoid)
        self._translate = translate
        self._by_present: dict[frozenset[str], tuple[str, Dfa]] = {}
        self._by_text: dict[str, Dfa] = {}

    def get(self, present: frozenset[str]) -> tuple[str, Dfa]:
        hit = self._by_present.get(present)
        if hit is not None:
            return hit
        text = local_formula(present, self.service_priority, self.avoid)
        dfa = self._by_text.get(text)
        if dfa is None:
            if self._translate is None:
                self._translate = default_translator()
            dfa = self._translate(text)
            self._by_text[text] = dfa
        self._by_present[present] = (text, dfa)
        return text, dfa
