"""The paper's planner, pure: no sockets, files, clocks or processes.

Each definition of Ulusoy, Marrazzo and Belta (RSS 2013) has a module named after it:

* :mod:`.ltl` — LTL → Büchi (B) and scLTL → DFA (A) translators.
* :mod:`.automata` — the Büchi automaton and DFA data types (symbolic guards).
* :mod:`.transition_system` — T, the grid as a weighted transition system (Sec. IV-A).
* :mod:`.global_product` — G = T ⊗ B, pruning and the distance-to-acceptance ``fd`` (Alg. 3, lines 1–6).
* :mod:`.local_system` — U, the local transition system of the sensing window (Alg. 1).
* :mod:`.local_formula` — φ_l, the local formula from the sensed requests (Alg. 2).
* :mod:`.local_product` — L = U ⊗ A and its search (Alg. 3, lines 10–21).
* :mod:`.controller` — the receding-horizon controller (Alg. 3).
* :mod:`.served_requests` — "serviced means gone": the requests served at a decision, out of φ_l.
* :mod:`.deferral` — service requests no local plan can serve (adaptive mode) and why an abort.
* :mod:`.known_map` — the adaptive mode's memory of sensed avoidance cells and its distances.
* :mod:`.graph_search` — the graph toolbox they share (Tarjan, reachability, exploration).
"""
