"""The ground station: the receding-horizon temporal-logic planner of Ulusoy, Marrazzo and
Belta (RSS 2013) and its edges.

Pure core (no sockets, files, clocks or processes): :mod:`ground_station.planner` (the
LTL/scLTL translators, T, G, U, φ_l, L and the receding-horizon controller; the mission
model is the kernel's, :mod:`rhtl.mission`). Edges: the ``cli_*`` modules, the mission
runner, the recorder and replay; the flight interface is reached only through its process
(:class:`rhtl.onboard_client.OnboardClient`).
"""
