"""scLTL → minimal complete DFA over finite words (informative good prefixes).

A DFA state is a *residual* formula in normal form: what remains to be satisfied after
the prefix read so far (formula progression). The successor function of a residual is a
reduced ordered decision diagram over the propositions (fixed order: sorted) whose leaves
are successor residuals, built compositionally like a BDD: a literal is one decision
node, ``&&``/``||`` are the diagram *apply* of their operands' diagrams (leaves combined
with the normal-form smart constructors), ``X a`` is the leaf ``a``, ``a U b`` is
``D(b) || (D(a) && leaf(a U b))`` and ``<> a`` is ``D(a) || leaf(<> a)``. Diagrams of
subformulas and apply results are memoised across states, so the conjuncts a planner
formula repeats in every state are unfolded once, and no state ever costs 2^AP.

A state accepts when its residual holds "after the end of the word" (no proposition and
no negated proposition holds there; see :func:`ground_station.planner.ltl.semantics.
holds_on_finite_cosafe`), so the DFA accepts exactly the informative good prefixes: every
eventuality is met inside the word, hence every extension satisfies the formula.
Accepting states are closed under successors (they merge into one accepting sink).

Minimisation is Moore partition refinement on the diagrams: leaves are relabelled with
block numbers and the diagram reduced again; reduced ordered diagrams are canonical, so
two states are merged exactly when they have the same transition function up to blocks.
States are named ``q0`` (initial), ``q1``… in breadth-first order; each edge's guard is
a disjunction of pairwise disjoint cubes read off the final diagram (a cube common to
both branches of a node drops that node's literal).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

from ground_station.planner.automata import Cube, Dfa, Edge, Guard
from ground_station.planner.ltl.alternating import bar
from ground_station.planner.ltl.syntax import (
    And,
    Const,
    Eventually,
    Formula,
    Next,
    Not,
    Or,
    Prop,
    Until,
)


def holds_after_end(f: Formula) -> bool:
    """Whether a normal-form co-safe formula is satisfied with nothing left to read."""
    if isinstance(f, Const):
        return f.value
    if isinstance(f, Prop | Not):
        return False
    if isinstance(f, And):
        return all(holds_after_end(a) for a in f.args)
    if isinstance(f, Or):
        return any(holds_after_end(a) for a in f.args)
    if isinstance(f, Next | Eventually):
        return holds_after_end(f.arg)
    if isinstance(f, Until):
        return holds_after_end(f.right)
    raise TypeError(f"{f} is not a co-safe normal form")


Residual = frozenset[frozenset[Formula]]  # an antichain: disjunction of conjunctions of states


def _minimal(sets: Iterable[frozenset[Formula]]) -> Residual:
    ordered = sorted(set(sets), key=len)
    kept: list[frozenset[Formula]] = []
    for s in ordered:
        if not any(k <= s for k in kept):
            kept.append(s)
    return frozenset(kept)


def residual_accepts(r: Residual) -> bool:
    return any(all(holds_after_end(q) for q in conj) for conj in r)


class _Diagrams:
    """Shared node store: node ids index ``var``/``low``/``high``; a leaf has
    ``var == len(order)`` and a payload (a residual formula or a block number)."""

    def __init__(self, order: Sequence[str]) -> None:
        self.order = tuple(order)
        self.index = {p: k for k, p in enumerate(self.order)}
        self.leaf_var = len(self.order)
        self.var: list[int] = []
        self.low: list[int] = []
        self.high: list[int] = []
        self.payload: list[object] = []
        self._unique: dict[tuple[int, int, int], int] = {}
        self._leaves: dict[object, int] = {}
        self._of_formula: dict[Formula, int] = {}
        self._apply: dict[tuple[bool, int, int], int] = {}
        self.true = self.leaf(frozenset([frozenset()]))
        self.false = self.leaf(frozenset())

    def leaf(self, payload: object) -> int:
        key = (type(payload).__name__, payload)
        k = self._leaves.get(key)
        if k is None:
            k = self._leaves[key] = len(self.var)
            self.var.append(self.leaf_var)
            self.low.append(-1)
            self.high.append(-1)
            self.payload.append(payload)
        return k

    def node(self, var: int, low: int, high: int) -> int:
        if low == high:
            return low
        key = (var, low, high)
        k = self._unique.get(key)
        if k is None:
            k = self._unique[key] = len(self.var)
            self.var.append(var)
            self.low.append(low)
            self.high.append(high)
            self.payload.append(None)
        return k

    def apply(self, conj: bool, x: int, y: int) -> int:
        t, f = self.true, self.false
        if conj:
            if x == f or y == f:
                return f
            if x in (t, y):
                return y
            if y == t:
                return x
        else:
            if x == t or y == t:
                return t
            if x in (f, y):
                return y
            if y == f:
                return x
        if y < x:
            x, y = y, x
        key = (conj, x, y)
        hit = self._apply.get(key)
        if hit is not None:
            return hit
        vx, vy = self.var[x], self.var[y]
        if vx == self.leaf_var and vy == self.leaf_var:
            a, b = self.payload[x], self.payload[y]
            assert isinstance(a, frozenset) and isinstance(b, frozenset)
            out = self.leaf(_minimal(s | t for s in a for t in b) if conj else _minimal(a | b))
        else:
            v = min(vx, vy)
            x0, x1 = (self.low[x], self.high[x]) if vx == v else (x, x)
            y0, y1 = (self.low[y], self.high[y]) if vy == v else (y, y)
            out = self.node(v, self.apply(conj, x0, y0), self.apply(conj, x1, y1))
        self._apply[key] = out
        return out

    def of(self, f: Formula) -> int:
        """The successor diagram of a normal-form co-safe formula."""
        hit = self._of_formula.get(f)
        if hit is not None:
            return hit
        out: int
        if isinstance(f, Const):
            out = self.true if f.value else self.false
        elif isinstance(f, Prop):
            out = self.node(self.index[f.name], self.false, self.true)
        elif isinstance(f, Not) and isinstance(f.arg, Prop):
            out = self.node(self.index[f.arg.name], self.true, self.false)
        elif isinstance(f, And | Or):
            conj = isinstance(f, And)
            out = self.of(f.args[0])
            for a in f.args[1:]:
                out = self.apply(conj, out, self.of(a))
        elif isinstance(f, Next):
            out = self.leaf(frozenset(bar(f.arg)))
        elif isinstance(f, Until):
            out = self.apply(
                False,
                self.of(f.right),
                self.apply(True, self.of(f.left), self.leaf(frozenset([frozenset([f])]))),
            )
        elif isinstance(f, Eventually):
            out = self.apply(False, self.of(f.arg), self.leaf(frozenset([frozenset([f])])))
        else:
            raise TypeError(f"{f} is not a co-safe normal form")
        self._of_formula[f] = out
        return out

    def of_residual(self, r: Residual) -> int:
        """The successor diagram of a residual (a disjunction of conjunctions of states)."""
        out = self.false
        for conj in sorted(r, key=lambda c: sorted(map(str, c))):
            d = self.true
            for q in sorted(conj, key=str):
                d = self.apply(True, d, self.of(q))
            out = self.apply(False, out, d)
        return out

    def relabel(self, k: int, label: dict[int, int], memo: dict[int, int]) -> int:
        """The diagram with each leaf ``k`` replaced by the leaf ``("block", label[k])``."""
        hit = memo.get(k)
        if hit is not None:
            return hit
        if self.var[k] == self.leaf_var:
            out = self.leaf(("block", label[k]))
        else:
            out = self.node(
                self.var[k],
                self.relabel(self.low[k], label, memo),
                self.relabel(self.high[k], label, memo),
            )
        memo[k] = out
        return out

    def topological(self, roots: Sequence[int]) -> list[int]:
        """The decision nodes below ``roots``, children before parents."""
        out: list[int] = []
        seen: set[int] = set()
        for root in roots:
            stack = [(root, False)]
            while stack:
                n, expanded = stack.pop()
                if expanded:
                    out.append(n)
                    continue
                if n in seen or self.var[n] == self.leaf_var:
                    continue
                seen.add(n)
                stack.append((n, True))
                stack.append((self.high[n], False))
                stack.append((self.low[n], False))
        return out

    def leaves_in_order(self, k: int) -> list[int]:
        """Leaves reachable from ``k``, low branch first, without repeats."""
        out: dict[int, None] = {}
        stack = [k]
        seen: set[int] = set()
        while stack:
            n = stack.pop()
            if n in seen:
                continue
            seen.add(n)
            if self.var[n] == self.leaf_var:
                out[n] = None
            else:
                stack.append(self.high[n])
                stack.append(self.low[n])
        return list(out)

    def cubes(
        self, k: int, memo: dict[int, dict[int, frozenset[frozenset[str]]]]
    ) -> dict[int, frozenset[frozenset[str]]]:
        """For each leaf below ``k``, pairwise disjoint cubes (sets of literals ``p`` /
        ``!p``) covering exactly the letters that lead there; a cube shared by both
        branches of a node drops that node's literal."""
        hit = memo.get(k)
        if hit is not None:
            return hit
        out: dict[int, frozenset[frozenset[str]]]
        if self.var[k] == self.leaf_var:
            out = {k: frozenset([frozenset()])}
        else:
            p = self.order[self.var[k]]
            neg_p, pos_p = frozenset(["!" + p]), frozenset([p])
            low, high = self.cubes(self.low[k], memo), self.cubes(self.high[k], memo)
            out = {}
            for leaf, lo in low.items():
                hi = high.get(leaf)
                if hi is None:
                    out[leaf] = frozenset([c | neg_p for c in lo])
                else:
                    both = lo & hi
                    out[leaf] = both.union(
                        [c | neg_p for c in lo - both], [c | pos_p for c in hi - both]
                    )
            for leaf, hi in high.items():
                if leaf not in low:
                    out[leaf] = frozenset([c | pos_p for c in hi])
        memo[k] = out
        return out


def _cube(literals: frozenset[str]) -> Cube:
    return Cube(
        frozenset(x for x in literals if x[0] != "!"),
        frozenset(x[1:] for x in literals if x[0] == "!"),
    )


def build_dfa(formula: Formula, props: tuple[str, ...]) -> Dfa:
    """The minimal complete DFA of a co-safe formula in normal form, over ``props``."""
    dd = _Diagrams(sorted(props))
    start: Residual = frozenset(bar(formula))
    residuals: list[Residual] = [start]
    index: dict[Residual, int] = {start: 0}
    diagrams: list[int] = []
    k = 0
    while k < len(residuals):
        d = dd.of_residual(residuals[k])
        diagrams.append(d)
        for leaf in dd.leaves_in_order(d):
            r = dd.payload[leaf]
            assert isinstance(r, frozenset)
            if r not in index:
                index[r] = len(residuals)
                residuals.append(r)
        k += 1

    # Moore refinement on (accepting, diagram with leaves relabelled by block). Each round
    # re-reduces the diagrams bottom-up over one topological list of their nodes, with
    # round-local node numbers; only the final partition is built as real nodes.
    accepting_residual = [residual_accepts(r) for r in residuals]
    block = [1 if acc else 0 for acc in accepting_residual]
    count = len(set(block))
    leaf_of = {dd.leaf(r): i for i, r in enumerate(residuals)}
    topo = dd.topological(diagrams)
    while True:
        local: dict[int, int] = {leaf: -1 - block[i] for leaf, i in leaf_of.items()}
        table: dict[tuple[int, int, int], int] = {}
        for n in topo:
            lo, hi = local[dd.low[n]], local[dd.high[n]]
            if lo == hi:
                local[n] = lo
            else:
                local[n] = table.setdefault((dd.var[n], lo, hi), len(table))
        ids: dict[tuple[int, int], int] = {}
        new_block = [
            ids.setdefault((block[i], local[diagrams[i]]), len(ids)) for i in range(len(residuals))
        ]
        if len(ids) == count:
            break
        block, count = new_block, len(ids)
    label = {leaf: block[i] for leaf, i in leaf_of.items()}
    memo: dict[int, int] = {}
    final = {block[i]: dd.relabel(diagrams[i], label, memo) for i in range(len(residuals))}
    block_accepts = {block[i]: accepting_residual[i] for i in range(len(residuals))}

    # name the blocks in breadth-first order from the initial state
    name: dict[int, str] = {block[0]: "q0"}
    queue = [block[0]]
    edges: list[Edge] = []
    accepting: set[str] = set()
    cube_memo: dict[int, dict[int, frozenset[frozenset[str]]]] = {}
    cube_of: dict[frozenset[str], Cube] = {}
    qi = 0
    while qi < len(queue):
        b = queue[qi]
        qi += 1
        d = final[b]
        if block_accepts[b]:
            accepting.add(name[b])
        targets = []
        for leaf in dd.leaves_in_order(d):
            payload = dd.payload[leaf]
            assert isinstance(payload, tuple)
            tb = payload[1]
            targets.append((leaf, tb))
            if tb not in name:
                name[tb] = f"q{len(name)}"
                queue.append(tb)
        by_leaf = dd.cubes(d, cube_memo)
        for leaf, tb in sorted(targets, key=lambda x: int(name[x[1]][1:])):
            lits = by_leaf[leaf]
            cubes = [cube_of.get(c) or cube_of.setdefault(c, _cube(c)) for c in lits]
            edges.append(
                Edge(name[b], Guard(tuple(cubes)) if len(cubes) == 1 else Guard.of(cubes), name[tb])
            )
    return Dfa(
        props=props,
        states=tuple(name[b] for b in queue),
        initial="q0",
        accepting=frozenset(accepting),
        edges=tuple(edges),
    )
