"""Vector fields: Belta–Habets facet conditions on random rectangles, continuity on the
shared facet, and simulated trajectories that stay in current ∪ target and arrive."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from onboard.cell_motion import ArrivalDetector, ArrivalParams, excursion_m
from onboard.vector_field import (
    ALL_FACETS,
    CellTransitionField,
    Facet,
    FieldParams,
    Rect,
    control_to_facet_vertex_velocities,
    control_to_facet_violations,
    invariance_gains,
    invariance_vertex_velocities,
    invariance_violations,
    limit_speed,
    multi_affine,
    shared_facet,
)

RNG = np.random.default_rng(20130624)


def random_pair(rng: np.random.Generator) -> tuple[Rect, Rect, Facet]:
    """A random rectangle and a neighbour across a random facet (same lateral extent)."""
    x0, y0 = rng.uniform(-5, 5, size=2)
    w, h = rng.uniform(0.2, 3.0, size=2)
    cur = Rect((x0, y0), (x0 + w, y0 + h))
    f = ALL_FACETS[rng.integers(4)]
    depth = rng.uniform(0.2, 3.0)
    lo, hi = list(cur.min_enu_m), list(cur.max_enu_m)
    if f.side > 0:
        lo[f.axis], hi[f.axis] = hi[f.axis], hi[f.axis] + depth
    else:
        lo[f.axis], hi[f.axis] = lo[f.axis] - depth, lo[f.axis]
    return cur, Rect(tuple(lo), tuple(hi)), f


def facet_points(rect: Rect, f: Facet, n: int = 25) -> np.ndarray:
    s = np.linspace(0.0, 1.0, n)
    pts = np.zeros((n, 2))
    pts[:, f.axis] = rect.max_enu_m[f.axis] if f.side > 0 else rect.min_enu_m[f.axis]
    o = 1 - f.axis
    pts[:, o] = rect.min_enu_m[o] + s * (rect.max_enu_m[o] - rect.min_enu_m[o])
    return pts


@pytest.mark.parametrize("trial", range(200))
def test_control_to_facet_conditions_hold_at_vertices_and_along_facets(trial: int) -> None:
    cur, _, f = random_pair(RNG)
    a, b = RNG.uniform(0.05, 2.0, size=2)
    vv = control_to_facet_vertex_velocities(cur, f, a, b)
    assert control_to_facet_violations(cur, f, vv) == []
    # the interpolated field on every facet, not only at vertices
    for g in ALL_FACETS:
        for p in facet_points(cur, g):
            u = multi_affine(cur, vv, p)
            if g == f:
                assert g.normal @ u > 0
            else:
                assert g.normal @ u < 0
    # and everywhere inside the flow has a positive exit component
    for p in RNG.uniform(cur.min_enu_m, cur.max_enu_m, size=(50, 2)):
        assert f.normal @ multi_affine(cur, vv, p) > 0


@pytest.mark.parametrize("trial", range(200))
def test_invariance_conditions_hold_on_random_rectangles(trial: int) -> None:
    _, tgt, f = random_pair(RNG)
    a, b = RNG.uniform(0.05, 2.0, size=2)
    vv = invariance_vertex_velocities(tgt, invariance_gains(tgt, f.axis, a, b))
    assert invariance_violations(tgt, vv) == []
    for g in ALL_FACETS:
        for p in facet_points(tgt, g):
            assert g.normal @ multi_affine(tgt, vv, p) < 0
    # the centre is an equilibrium
    assert np.allclose(multi_affine(tgt, vv, tgt.center_enu_m), 0.0, atol=1e-12)


def test_condition_checkers_catch_bad_vertex_velocities() -> None:
    r = Rect((0.0, 0.0), (1.0, 1.0))
    east = Facet(0, 1)
    vv = control_to_facet_vertex_velocities(r, east, 1.0, 0.5)
    bad = vv.copy()
    bad[0] = [1.0, -0.5]  # south-west vertex pointing out through the south facet
    assert any("blocked facet" in s for s in control_to_facet_violations(r, east, bad))
    bad = vv.copy()
    bad[3] = [-0.1, -0.5]  # north-east vertex not pointing out through the exit
    assert any("exit facet" in s for s in control_to_facet_violations(r, east, bad))
    inv = invariance_vertex_velocities(r, (1.0, 1.0))
    inv[1] = [0.2, 0.3]
    assert invariance_violations(r, inv)


@pytest.mark.parametrize("trial", range(100))
def test_fields_agree_on_the_shared_facet(trial: int) -> None:
    cur, tgt, f = random_pair(RNG)
    assert shared_facet(cur, tgt) == f
    params = FieldParams(
        speed_mps=float(RNG.uniform(0.1, 1.0)),
        lateral_speed_mps=float(RNG.uniform(0.1, 1.0)),
        max_speed_mps=10.0,
    )
    field = CellTransitionField(cur, tgt, params)
    assert field.current_vertex_vel is not None
    for p in facet_points(cur, f):
        u_cur = multi_affine(cur, field.current_vertex_vel, p)
        u_tgt = multi_affine(tgt, field.target_vertex_vel, p)
        assert np.allclose(u_cur, u_tgt, atol=1e-9)


def test_non_adjacent_rectangles_are_refused() -> None:
    with pytest.raises(ValueError, match="share a full facet"):
        shared_facet(Rect((0, 0), (1, 1)), Rect((2, 0), (3, 1)))
    with pytest.raises(ValueError, match="share a full facet"):
        shared_facet(Rect((0, 0), (1, 1)), Rect((1, 0.5), (2, 1.5)))  # offset neighbour


def test_speed_limit_scales_down_only() -> None:
    assert np.allclose(limit_speed(np.array([3.0, 4.0]), 1.0), [0.6, 0.8])
    assert np.allclose(limit_speed(np.array([0.3, 0.4]), 1.0), [0.3, 0.4])


def simulate(
    field: CellTransitionField, p0: np.ndarray, dt: float, t_end: float, lag_s: float = 0.0
):
    """Integrate a point (optionally with first-order velocity lag) through the field."""
    p = np.array(p0, dtype=float)
    v = np.zeros(3)
    path = [p.copy()]
    for _ in range(int(t_end / dt)):
        cmd = field.velocity_enu_mps(p, 1.0)
        v = cmd if lag_s == 0 else v + (cmd - v) * (dt / lag_s)
        p = p + v * dt
        path.append(p.copy())
    return np.array(path)


@pytest.mark.parametrize("trial", range(25))
def test_trajectories_stay_in_current_union_target_and_reach_the_target(trial: int) -> None:
    cur, tgt, _ = random_pair(RNG)
    field = CellTransitionField(
        cur, tgt, FieldParams(speed_mps=0.5, lateral_speed_mps=0.4, max_speed_mps=0.6)
    )
    start = np.array([*RNG.uniform(cur.min_enu_m, cur.max_enu_m), 0.8])
    path = simulate(field, start, dt=0.004, t_end=40.0)
    assert max(excursion_m(p, (cur, tgt)) for p in path) == 0.0
    # once in the target it never leaves it again
    inside = np.array([tgt.contains(p) for p in path])
    first = int(np.argmax(inside))
    assert inside[first] and inside[first:].all()
    assert np.linalg.norm(path[-1, :2] - tgt.center_enu_m) < 0.02 * max(tgt.size_m)
    assert abs(path[-1, 2] - 1.0) < 1e-3


def test_hold_field_returns_to_centre_and_stays() -> None:
    r = Rect((0.0, 0.0), (0.6, 0.6))
    field = CellTransitionField(r, r)
    path = simulate(field, np.array([0.05, 0.58, 1.0]), dt=0.002, t_end=8.0)
    assert all(r.contains(p) for p in path)
    assert np.linalg.norm(path[-1, :2] - r.center_enu_m) < 1e-3


def test_grid_path_with_turns_and_velocity_lag_stays_inside() -> None:
    """A 0.6 m grid path with turns, flown by a point with 0.15 s velocity lag and the
    arrival rule between moves, never leaves current ∪ target."""
    cell = 0.6
    path_cells = [(3, 1), (3, 2), (4, 2), (4, 3), (3, 3), (2, 3), (2, 2), (2, 1)]

    def rect(c):
        return Rect((c[0] * cell, c[1] * cell), ((c[0] + 1) * cell, (c[1] + 1) * cell))

    p = np.array([*rect(path_cells[0]).center_enu_m, 1.0])
    v = np.zeros(3)
    dt, t, worst = 0.002, 0.0, 0.0
    for cur_c, tgt_c in itertools.pairwise(path_cells):
        cur, tgt = rect(cur_c), rect(tgt_c)
        field = CellTransitionField(cur, tgt)
        arrival = ArrivalDetector(tgt, ArrivalParams())
        for _ in range(int(10 / dt)):
            v = v + (field.velocity_enu_mps(p, 1.0) - v) * (dt / 0.15)
            p = p + v * dt
            t += dt
            worst = max(worst, excursion_m(p, (cur, tgt)))
            if arrival.update(t, p, math.hypot(v[0], v[1])):
                break
        else:
            pytest.fail(f"never arrived in {tgt_c}")
    assert worst == 0.0


def test_arrival_needs_margin_dwell_and_low_speed() -> None:
    tgt = Rect((0.0, 0.0), (0.6, 0.6))
    det = ArrivalDetector(tgt, ArrivalParams(margin_m=0.1, dwell_s=0.2, max_speed_mps=0.3))
    assert not det.update(0.0, (0.05, 0.3), 0.1)  # inside the cell but within the margin
    assert not det.update(0.1, (0.3, 0.3), 0.1)
    assert not det.update(0.2, (0.3, 0.3), 0.5)  # too fast: the dwell restarts
    assert not det.update(0.3, (0.3, 0.3), 0.1)
    assert not det.update(0.45, (0.3, 0.3), 0.1)
    assert det.update(0.5, (0.3, 0.3), 0.1)
    assert det.arrived_at_s == 0.5


def test_excursion_is_distance_outside_the_union() -> None:
    a, b = Rect((0, 0), (1, 1)), Rect((1, 0), (2, 1))
    assert excursion_m((1.5, 0.5), (a, b)) == 0.0
    assert excursion_m((1.5, 1.25), (a, b)) == pytest.approx(0.25)
    assert excursion_m((-0.3, -0.4), (a, b)) == pytest.approx(0.5)
