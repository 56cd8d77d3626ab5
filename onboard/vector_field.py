"""Multi-affine vector fields that move a point between adjacent rectangles (pure math).

Paper Sec. III Rem. III.3 and Sec. V-B, after Belta & Habets (2006, control of multi-affine
systems on rectangles) and Kloetzer & Belta (2006): to fly from the *current* cell to an
adjacent *target* cell the vehicle follows

* a **control-to-facet** field on the current rectangle: every trajectory leaves it in
  finite time through the exit facet (the one shared with the target) and through no other;
* an **invariance** field on the target rectangle: no trajectory leaves it and all converge
  to its centre.

Both fields are multi-affine (bilinear in the plane): a vertex velocity is chosen at each
of the four corners and interpolated inside. Belta & Habets show that a multi-affine field
satisfies a facet condition everywhere on a facet iff it does at the facet's vertices
(a multi-affine function restricted to a facet is a convex combination of its vertex
values), so the guarantees reduce to linear inequalities on the vertex velocities:

* control-to-facet, exit facet F_e with outer normal n_e: ``n_e . u(v) > 0`` for every vertex
  v (flow towards F_e everywhere, so the cell is left in finite time), and
  ``n_F . u(v) < 0`` for every other facet F and every vertex v of F (blocked facets);
* invariance: ``n_F . u(v) < 0`` for every facet F and every vertex v of F, and the
  field's only equilibrium is the centre (we use ``u(v) = K (c - v)`` with K > 0 diagonal,
  which makes the interpolated field affine, ``u(p) = K (c - p)``).

Design decisions:

* The control-to-facet vertex velocities are ``a`` along the exit normal and ``b`` towards
  the exit facet's centre line laterally; the invariance gains are ``K_exit = 2a/h_exit``
  and ``K_lat = 2b/w_lat``. On the shared facet both fields equal ``(a, b (c_lat - p_lat) /
  (w_lat/2))``, so the flown field is continuous across the facet (paper's Fig. 3).
* The speed limit scales a velocity down by a positive factor. A positive scaling keeps the
  sign of every ``n . u``, so the facet conditions still hold pointwise after it.
* Altitude is held separately (vertical velocity from the altitude error); the fields are
  planar, in the ENU east/north plane of the grid. Yaw is fixed by the caller.
* Everything is in ENU metres and m/s (``_enu_``); conversion to NED happens at the link.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

Vec2 = tuple[float, float]
Point = Sequence[float] | np.ndarray  # an ENU point or vector, metres or m/s


@dataclass(frozen=True)
class Rect:
    """An axis-aligned rectangle in the ENU east/north plane, metres."""

    min_enu_m: Vec2
    max_enu_m: Vec2

    def __post_init__(self) -> None:
        if not (self.max_enu_m[0] > self.min_enu_m[0] and self.max_enu_m[1] > self.min_enu_m[1]):
            raise ValueError(
                f"rectangle {self.min_enu_m}..{self.max_enu_m}: expected max > min on both axes"
            )

    @classmethod
    def from_bounds(cls, bounds: Sequence[float]) -> Rect:
        """From ``(east_min, north_min, east_max, north_max)`` as ``Grid.bounds_enu_m`` gives."""
        return cls((float(bounds[0]), float(bounds[1])), (float(bounds[2]), float(bounds[3])))

    @property
    def center_enu_m(self) -> np.ndarray:
        return (np.asarray(self.min_enu_m) + np.asarray(self.max_enu_m)) / 2.0

    @property
    def size_m(self) -> np.ndarray:
        return np.asarray(self.max_enu_m) - np.asarray(self.min_enu_m)

    def vertices_enu_m(self) -> np.ndarray:
        """The 4 corners, shape (4, 2), in the order (min,min), (max,min), (min,max), (max,max):
        vertex k has bit 0 of k selecting east max and bit 1 north max."""
        (x0, y0), (x1, y1) = self.min_enu_m, self.max_enu_m
        return np.array([[x0, y0], [x1, y0], [x0, y1], [x1, y1]], dtype=float)

    def contains(self, p_enu_m: Point, margin_m: float = 0.0) -> bool:
        """True if the point lies inside the rectangle shrunk by ``margin_m`` (grown if < 0)."""
        x, y = float(p_enu_m[0]), float(p_enu_m[1])
        return (
            self.min_enu_m[0] + margin_m <= x <= self.max_enu_m[0] - margin_m
            and self.min_enu_m[1] + margin_m <= y <= self.max_enu_m[1] - margin_m
        )

    def distance_outside_m(self, p_enu_m: Point) -> float:
        """Euclidean distance from the point to the rectangle (0 inside)."""
        dx = max(self.min_enu_m[0] - p_enu_m[0], 0.0, p_enu_m[0] - self.max_enu_m[0])
        dy = max(self.min_enu_m[1] - p_enu_m[1], 0.0, p_enu_m[1] - self.max_enu_m[1])
        return math.hypot(dx, dy)

    def grown(self, margin_m: float) -> Rect:
        return Rect(
            (self.min_enu_m[0] - margin_m, self.min_enu_m[1] - margin_m),
            (self.max_enu_m[0] + margin_m, self.max_enu_m[1] + margin_m),
        )


@dataclass(frozen=True)
class Facet:
    """A facet of a rectangle: ``axis`` 0 (east) or 1 (north), ``side`` +1 (max) or -1 (min)."""

    axis: int
    side: int

    @property
    def normal(self) -> np.ndarray:
        """Outer unit normal."""
        n = np.zeros(2)
        n[self.axis] = float(self.side)
        return n

    def vertex_indices(self) -> tuple[int, int]:
        """Indices (in :meth:`Rect.vertices_enu_m` order) of the facet's two vertices."""
        bit = 1 << self.axis
        on = [k for k in range(4) if bool(k & bit) == (self.side > 0)]
        return (on[0], on[1])


ALL_FACETS: tuple[Facet, ...] = (Facet(0, -1), Facet(0, 1), Facet(1, -1), Facet(1, 1))


def shared_facet(current: Rect, target: Rect, tol_m: float = 1e-9) -> Facet:
    """The facet of ``current`` that ``target`` lies across, sharing it whole.

    Raises ``ValueError`` if the rectangles are not adjacent along a full facet."""
    for f in ALL_FACETS:
        a, o = f.axis, 1 - f.axis
        cur_plane = current.max_enu_m[a] if f.side > 0 else current.min_enu_m[a]
        tgt_plane = target.min_enu_m[a] if f.side > 0 else target.max_enu_m[a]
        if (
            abs(cur_plane - tgt_plane) <= tol_m
            and abs(current.min_enu_m[o] - target.min_enu_m[o]) <= tol_m
            and abs(current.max_enu_m[o] - target.max_enu_m[o]) <= tol_m
        ):
            return f
    raise ValueError(f"rectangles {current} and {target} do not share a full facet")


# ----------------------------------------------------------------------------- vertex velocities


def control_to_facet_vertex_velocities(
    rect: Rect, exit_facet: Facet, exit_speed_mps: float, lateral_speed_mps: float
) -> np.ndarray:
    """Vertex velocities (4, 2) m/s ENU driving every trajectory out through ``exit_facet``.

    Each vertex gets ``exit_speed_mps`` along the exit normal and ``lateral_speed_mps``
    towards the exit facet's centre line (so the blocked side facets are strictly entered)."""
    if exit_speed_mps <= 0 or lateral_speed_mps <= 0:
        raise ValueError("exit and lateral speeds must be positive")
    a, o = exit_facet.axis, 1 - exit_facet.axis
    c = rect.center_enu_m
    out = np.zeros((4, 2))
    for k, v in enumerate(rect.vertices_enu_m()):
        out[k, a] = exit_speed_mps * exit_facet.side
        out[k, o] = lateral_speed_mps * math.copysign(1.0, c[o] - v[o])
    return out


def invariance_gains(
    target: Rect, entry_axis: int, exit_speed_mps: float, lateral_speed_mps: float
) -> np.ndarray:
    """Diagonal gains K (1/s, per ENU axis) of the invariance field ``u = K (c - p)`` on the
    target, chosen so it equals the control-to-facet field on the shared facet."""
    k = np.zeros(2)
    size = target.size_m
    k[entry_axis] = 2.0 * exit_speed_mps / size[entry_axis]
    k[1 - entry_axis] = 2.0 * lateral_speed_mps / size[1 - entry_axis]
    return k


def invariance_vertex_velocities(rect: Rect, gains_per_s: Point) -> np.ndarray:
    """Vertex velocities (4, 2) ``K (c - v)`` pointing into the rectangle, towards its centre."""
    k = np.asarray(gains_per_s, dtype=float)
    if np.any(k <= 0):
        raise ValueError("invariance gains must be positive")
    return (rect.center_enu_m - rect.vertices_enu_m()) * k


def multi_affine(rect: Rect, vertex_vel: np.ndarray, p_enu_m: Point) -> np.ndarray:
    """Bilinear (multi-affine) interpolation of vertex velocities at ``p`` (extrapolates outside)."""
    s = (np.asarray(p_enu_m[:2], dtype=float) - np.asarray(rect.min_enu_m)) / rect.size_m
    w = np.array([(1 - s[0]) * (1 - s[1]), s[0] * (1 - s[1]), (1 - s[0]) * s[1], s[0] * s[1]])
    return w @ np.asarray(vertex_vel, dtype=float)


# ----------------------------------------------------------------------------- conditions


def control_to_facet_violations(
    rect: Rect, exit_facet: Facet, vertex_vel: np.ndarray, tol: float = 0.0
) -> list[str]:
    """The Belta–Habets conditions for control-to-facet that ``vertex_vel`` breaks (empty: all hold)."""
    bad: list[str] = []
    verts = rect.vertices_enu_m()
    n_e = exit_facet.normal
    for k in range(4):
        if not n_e @ vertex_vel[k] > tol:
            bad.append(
                f"vertex {verts[k].tolist()}: velocity {vertex_vel[k].tolist()} does not point out through the exit facet"
            )
    for f in ALL_FACETS:
        if f == exit_facet:
            continue
        for k in f.vertex_indices():
            if not f.normal @ vertex_vel[k] < -tol:
                bad.append(
                    f"vertex {verts[k].tolist()}: velocity {vertex_vel[k].tolist()} does not enter blocked facet {f}"
                )
    return bad


def invariance_violations(rect: Rect, vertex_vel: np.ndarray, tol: float = 0.0) -> list[str]:
    """The invariance conditions that ``vertex_vel`` breaks (empty: all hold)."""
    bad: list[str] = []
    verts = rect.vertices_enu_m()
    for f in ALL_FACETS:
        for k in f.vertex_indices():
            if not f.normal @ vertex_vel[k] < -tol:
                bad.append(
                    f"vertex {verts[k].tolist()}: velocity {vertex_vel[k].tolist()} leaves through facet {f}"
                )
    return bad


def limit_speed(vel_mps: np.ndarray, max_speed_mps: float) -> np.ndarray:
    """Scale a velocity down (never up) to ``max_speed_mps``; keeps its direction."""
    v = np.asarray(vel_mps, dtype=float)
    n = float(np.linalg.norm(v))
    return v * (max_speed_mps / n) if n > max_speed_mps > 0 else v


# ----------------------------------------------------------------------------- the transition


@dataclass(frozen=True)
class FieldParams:
    """Tuning of the cell-to-cell fields and the altitude hold."""

    speed_mps: float = 0.5  # along the exit normal in the current cell (a)
    lateral_speed_mps: float = 0.4  # towards the centre line at the vertices (b)
    max_speed_mps: float = 0.6  # horizontal speed limit
    altitude_gain_per_s: float = 1.5  # vertical velocity per metre of altitude error
    max_climb_mps: float = 0.5

    def __post_init__(self) -> None:
        for name in (
            "speed_mps",
            "lateral_speed_mps",
            "max_speed_mps",
            "altitude_gain_per_s",
            "max_climb_mps",
        ):
            if not getattr(self, name) > 0:
                raise ValueError(f"FieldParams.{name}: expected a positive number")


DEFAULT_FIELD_PARAMS = FieldParams()


class CellTransitionField:
    """The piecewise multi-affine field for one move current -> target (or a hold when
    ``target == current``): control-to-facet on the current rectangle, invariance on the
    target, continuous across the shared facet."""

    def __init__(
        self, current: Rect, target: Rect, params: FieldParams = DEFAULT_FIELD_PARAMS
    ) -> None:
        self.current = current
        self.target = target
        self.params = params
        a, b = params.speed_mps, params.lateral_speed_mps
        if current == target:
            self.exit_facet: Facet | None = None
            size = target.size_m
            # hold: gains as if entered along the longer axis, so holding is as stiff as arriving
            self.gains_per_s = np.array([2.0 * a / size[0], 2.0 * a / size[1]])
            self.current_vertex_vel = None
        else:
            self.exit_facet = shared_facet(current, target)
            self.gains_per_s = invariance_gains(target, self.exit_facet.axis, a, b)
            self.current_vertex_vel = control_to_facet_vertex_velocities(
                current, self.exit_facet, a, b
            )
        self.target_vertex_vel = invariance_vertex_velocities(target, self.gains_per_s)

    def in_target_region(self, p_enu_m: Point) -> bool:
        """True where the invariance field applies: in the target, or past the shared facet."""
        if self.exit_facet is None or self.target.contains(p_enu_m):
            return True
        if self.current.contains(p_enu_m):
            return False
        f = self.exit_facet
        plane = self.current.max_enu_m[f.axis] if f.side > 0 else self.current.min_enu_m[f.axis]
        return (p_enu_m[f.axis] - plane) * f.side > 0

    def planar_velocity_enu_mps(self, p_enu_m: Point) -> np.ndarray:
        """Horizontal ENU velocity (east, north) m/s at ``p``, speed-limited."""
        if self.in_target_region(p_enu_m):
            v = multi_affine(self.target, self.target_vertex_vel, p_enu_m)
        else:
            assert self.current_vertex_vel is not None
            v = multi_affine(self.current, self.current_vertex_vel, p_enu_m)
        return limit_speed(v, self.params.max_speed_mps)

    def velocity_enu_mps(self, p_enu_m: Point, altitude_m: float) -> np.ndarray:
        """3-D ENU velocity: the planar field plus the altitude hold ``k (alt - z)``."""
        vxy = self.planar_velocity_enu_mps(p_enu_m)
        vz = self.params.altitude_gain_per_s * (altitude_m - float(p_enu_m[2]))
        vz = max(-self.params.max_climb_mps, min(self.params.max_climb_mps, vz))
        return np.array([vxy[0], vxy[1], vz])
