"""Projector colours: the defaults, the rule that picks more, the hue/saturation metric the
classifier tells them apart by, and the ``[colors]`` table of a mission.

**The metric.** A colour is reduced to its *chroma vector* ``s (cos h, sin h)``: ``h`` and
``s`` are the HSV hue and saturation (0..1) as OpenCV defines them for 8-bit images
(``V = max``, ``S = (V - min) / V``, the hexcone hue). A uniform brightness change scales R,
G and B alike and leaves the vector where it is, so dimmer projectors, camera gain and
illumination gradients do not move it; whites and greys sit at the origin. The vision
classifier measures every pixel with :func:`chroma_value_from_rgb`, and the checks below
use the same function, so "separable" means separable to the classifier.

**Nominal colours** (what the projectors show) come from the mission's ``[colors]``, else
the paper's five (Sec. V-A) for the paper's request names, else the first free colour of
the palette (the paper's five, then seven spares): together they fill the colour wheel
every 30 degrees, twelve fully saturated colours, which the classifier separates
(chord 0.43, wash-out-line distance 0.42, both above :data:`MIN_SEPARATION`). A thirteenth
cannot be separated from its neighbours by hue and saturation; requests beyond twelve get
colours at the midpoints for drawing, and :func:`check_camera_colors` refuses them for a
camera. Planning on the grid (``rhtl plan``) needs no colour at all.

**Seen colours** (what the camera sees under the lab's projectors, ``rhtl vision
calibrate``): per label the mean colour ``seen`` and a ``tolerance`` (the chroma distance
the calibration frames' pixels stray from it), everywhere, and per projector region
(``[[colors.region]]``, a rectangle of cells lit by a projector with another white point).

::

    [colors]
    photo = "#00c800"                                            # nominal only
    free = { rgb = "#ebebeb", seen = "#f5ecdc", tolerance = 0.06 }
    [[colors.region]]
    name = "east"
    cells = [[6, 0], [10, 11]]                                   # SW and NE corner cells
    free = { seen = "#e6ecf5", tolerance = 0.05 }

A label without a ``seen`` in a region takes the one outside. Pure: no I/O.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from rhtl.grid import Cell, Grid
from rhtl.mission_fields import RGB, FieldReader, MissionError, short

FREE = "free"
MIN_SEPARATION = 0.3  # chroma distance between any two nominal colours
MIN_VALUE = 80  # HSV value (0..255) of every nominal colour: darker looks like a shadow
MAX_TOLERANCE = 1.0

# The paper's projector colours (Sec. V-A), as RGB 0..255.
PAPER_COLORS_RGB: Mapping[str, RGB] = {
    "photo": (0, 200, 0),  # hue 120
    "upload": (0, 0, 230),  # 240
    "unsafe": (240, 220, 0),  # 55
    "extinguish": (220, 0, 0),  # 0
    "assist": (0, 220, 220),  # 180
}
FREE_COLOR_RGB: RGB = (235, 235, 235)
# Fully saturated colours on the hues the paper leaves free, most separated first.
SPARE_COLORS_RGB: tuple[RGB, ...] = (
    (230, 0, 230),  # 300 magenta
    (255, 128, 0),  # 30 orange
    (120, 0, 255),  # 268 violet
    (0, 140, 70),  # 150 spring green
    (0, 128, 255),  # 210 azure
    (128, 255, 0),  # 90 chartreuse
    (255, 0, 128),  # 330 rose
)
MAX_CAMERA_COLORS = len(PAPER_COLORS_RGB) + len(SPARE_COLORS_RGB)


# ----------------------------------------------------------------------------- the metric


def chroma_value_from_rgb(rgb: np.ndarray | Sequence[Any]) -> tuple[np.ndarray, np.ndarray]:
    """Chroma vectors (..., 2) and HSV values (...) in 0..255 of RGB colours (..., 3) in
    0..255 (any numeric dtype)."""
    a = np.asarray(rgb, dtype=np.float32)
    r, g, b = a[..., 0], a[..., 1], a[..., 2]
    v = np.maximum(np.maximum(r, g), b)
    c = v - np.minimum(np.minimum(r, g), b)
    safe_c = np.where(c > 0, c, 1.0)
    # hexcone hue in sixths of a turn: 0 red, 1 yellow, 2 green, 3 cyan, 4 blue, 5 magenta
    h = np.where(
        v == r,
        ((g - b) / safe_c) % 6.0,
        np.where(v == g, (b - r) / safe_c + 2.0, (r - g) / safe_c + 4.0),
    )
    s = np.where(v > 0, c / np.where(v > 0, v, 1.0), 0.0)
    angle = h * np.float32(np.pi / 3.0)
    chroma = np.stack([s * np.cos(angle), s * np.sin(angle)], axis=-1).astype(np.float32)
    return chroma, v


def chroma_distance(a: RGB, b: RGB) -> float:
    ca, _ = chroma_value_from_rgb(a)
    cb, _ = chroma_value_from_rgb(b)
    return float(np.linalg.norm(ca - cb))


def segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    """Distance from point ``p`` to the segment from ``a`` to ``b`` (2-vectors)."""
    v = b - a
    t = float(np.clip(np.dot(p - a, v) / max(float(np.dot(v, v)), 1e-12), 0.0, 1.0))
    return float(np.linalg.norm(p - a - t * v))


def hex_rgb(rgb: Sequence[int]) -> str:
    return "#{:02x}{:02x}{:02x}".format(*(int(c) for c in rgb))


# ----------------------------------------------------------------------------- the table


@dataclass(frozen=True)
class Appearance:
    """What the camera sees of one label: the mean colour and the chroma distance its
    pixels stray from it (the acceptance radius of the classifier)."""

    seen_rgb: RGB
    tolerance: float


@dataclass(frozen=True)
class ColorRegion:
    """A rectangle of cells lit by one projector, with the appearances measured there."""

    name: str
    cell_min: Cell  # south-west corner cell, inclusive
    cell_max: Cell  # north-east corner cell, inclusive
    seen: tuple[tuple[str, Appearance], ...] = ()

    def contains(self, cell: Cell) -> bool:
        return (
            self.cell_min[0] <= cell[0] <= self.cell_max[0]
            and self.cell_min[1] <= cell[1] <= self.cell_max[1]
        )


@dataclass(frozen=True)
class MissionColors:
    """The mission's colours: nominal RGB for every request and ``free`` (file order, free
    last), the measured appearances outside the regions (empty: not calibrated) and the
    projector regions."""

    nominal: tuple[tuple[str, RGB], ...]
    seen: tuple[tuple[str, Appearance], ...] = ()
    regions: tuple[ColorRegion, ...] = ()

    @property
    def calibrated(self) -> bool:
        return bool(self.seen) or any(r.seen for r in self.regions)

    def seen_in(self, region: ColorRegion | None) -> dict[str, Appearance]:
        """Appearances that apply in ``region`` (None: outside every region)."""
        out = dict(self.seen)
        if region is not None:
            out.update(region.seen)
        return out


def default_colors(requests: Sequence[str]) -> MissionColors:
    return pick_colors(requests, {})


def pick_colors(requests: Sequence[str], given: Mapping[str, RGB]) -> MissionColors:
    """Nominal colours: the given ones; a request named as in the paper gets the paper's
    colour; every other request the first colour of the palette (the paper's five, then the
    spares) that is neither taken nor the paper colour of a request of this mission; beyond
    twelve, drawing colours the camera cannot separate (see the module docstring)."""
    table = dict(given)
    names = list(dict.fromkeys(requests))
    reserved = {PAPER_COLORS_RGB[n] for n in names if n in PAPER_COLORS_RGB and n not in table}
    palette = [*PAPER_COLORS_RGB.values(), *SPARE_COLORS_RGB]
    drawing = [_hue_rgb(15.0 + 30.0 * i) for i in range(12)]
    for name in names:
        if name in table:
            continue
        colour = PAPER_COLORS_RGB.get(name)
        if colour is None or colour in table.values():
            taken = set(table.values())
            free_palette = [c for c in palette if c not in taken and c not in reserved]
            free_drawing = [c for c in drawing if c not in taken]
            pool = free_palette or free_drawing or [_hue_rgb(7.5 + 15.0 * len(table))]
            colour = pool[0]
        table[name] = colour
    free = table.pop(FREE, FREE_COLOR_RGB)
    return MissionColors(nominal=(*((n, table[n]) for n in names), (FREE, free)))


def _hue_rgb(hue_deg: float) -> RGB:
    """A fully saturated colour of this hue at value 230."""
    h = (hue_deg % 360.0) / 60.0
    x = 1.0 - abs(h % 2.0 - 1.0)
    r, g, b = [(1, x, 0), (x, 1, 0), (0, 1, x), (0, x, 1), (x, 0, 1), (1, 0, x)][int(h) % 6]
    return (round(230 * r), round(230 * g), round(230 * b))


def parse_colors(
    reader: FieldReader, t: Mapping[str, Any], requests: Sequence[str], grid: Grid
) -> MissionColors:
    """The ``[colors]`` table (see the module docstring). Checks names, types and region
    geometry; whether a camera can use the colours is :func:`check_camera_colors`'s."""
    known = [*dict.fromkeys(requests), FREE]
    given: dict[str, RGB] = {}
    seen: dict[str, Appearance] = {}
    regions: list[ColorRegion] = []
    for key, value in t.items():
        path = f"[colors].{key}"
        if key == "region" and isinstance(value, list) and all(isinstance(v, dict) for v in value):
            regions = [
                _region(reader, v, f"[[colors.region]] #{i + 1}", known, grid)
                for i, v in enumerate(value)
            ]
            continue
        name = key if key == FREE else reader.name(key, path)
        if name not in known:
            raise reader.fail(
                path,
                f"'{name}' is not a request of this mission (expected one of: {', '.join(known)})",
            )
        if isinstance(value, dict):
            reader.unknown_keys(value, {"rgb", "seen", "tolerance"}, path)
            if "rgb" in value:
                given[name] = reader.rgb(value["rgb"], f"{path}.rgb")
            appearance = _appearance(reader, value, path)
            if appearance is not None:
                seen[name] = appearance
            elif "rgb" not in value:
                raise reader.fail(path, 'expected rgb = "#rrggbb" and/or seen + tolerance')
        else:
            given[name] = reader.rgb(value, path)
    requested = {n: c for n, c in given.items() if n != FREE}
    owner: dict[RGB, str] = {}
    for name, rgb in given.items():
        if rgb in owner:
            raise reader.fail(f"[colors].{name}", f"same colour as '{owner[rgb]}'")
        owner[rgb] = name
    nominal = pick_colors(requests, requested).nominal
    if FREE in given:
        nominal = (*nominal[:-1], (FREE, given[FREE]))
    for i, a in enumerate(regions):
        for b in regions[i + 1 :]:
            if _overlap(a, b):
                raise reader.fail(
                    f"[[colors.region]] '{b.name}'.cells",
                    f"overlaps region '{a.name}' (a cell is lit by one projector)",
                )
    return MissionColors(nominal=nominal, seen=tuple(seen.items()), regions=tuple(regions))


def _appearance(reader: FieldReader, value: Mapping[str, Any], path: str) -> Appearance | None:
    if "seen" not in value and "tolerance" not in value:
        return None
    if "seen" not in value or "tolerance" not in value:
        raise reader.fail(path, 'expected both seen = "#rrggbb" and tolerance = chroma distance')
    tol = reader.number(value["tolerance"], f"{path}.tolerance", positive=True)
    if tol > MAX_TOLERANCE:
        raise reader.fail(
            f"{path}.tolerance",
            f"expected a chroma distance in (0, {MAX_TOLERANCE:g}], got {short(value['tolerance'])}",
        )
    return Appearance(seen_rgb=reader.rgb(value["seen"], f"{path}.seen"), tolerance=tol)


def _region(
    reader: FieldReader, t: Mapping[str, Any], path: str, known: Sequence[str], grid: Grid
) -> ColorRegion:
    name = t.get("name", path.split(" ", 1)[1])
    if not isinstance(name, str) or not name:
        raise reader.fail(f"{path}.name", f"expected a non-empty string, got {short(name)}")
    if "cells" not in t:
        raise reader.fail(f"{path}.cells", "missing key (expected [[x0, y0], [x1, y1]])")
    corners = t["cells"]
    if not isinstance(corners, list) or len(corners) != 2:
        raise reader.fail(
            f"{path}.cells",
            f"expected the south-west and north-east corner cells [[x0, y0], [x1, y1]], got {short(corners)}",
        )
    lo = reader.cell(corners[0], f"{path}.cells[0]", grid)
    hi = reader.cell(corners[1], f"{path}.cells[1]", grid)
    if lo[0] > hi[0] or lo[1] > hi[1]:
        raise reader.fail(
            f"{path}.cells",
            f"{list(lo)} is not south-west of {list(hi)} (expected [[x0, y0], [x1, y1]])",
        )
    seen: dict[str, Appearance] = {}
    for key, value in t.items():
        if key in ("name", "cells"):
            continue
        p = f"{path}.{key}"
        if key not in known:
            raise reader.fail(
                p, f"unknown key (expected name, cells or one of: {', '.join(known)})"
            )
        if not isinstance(value, dict):
            raise reader.fail(
                p, f'expected {{ seen = "#rrggbb", tolerance = d }}, got {short(value)}'
            )
        reader.unknown_keys(value, {"seen", "tolerance"}, p)
        appearance = _appearance(reader, value, p)
        if appearance is None:
            raise reader.fail(p, 'expected both seen = "#rrggbb" and tolerance = chroma distance')
        seen[key] = appearance
    return ColorRegion(name=name, cell_min=lo, cell_max=hi, seen=tuple(seen.items()))


def _overlap(a: ColorRegion, b: ColorRegion) -> bool:
    return not (
        a.cell_max[0] < b.cell_min[0]
        or b.cell_max[0] < a.cell_min[0]
        or a.cell_max[1] < b.cell_min[1]
        or b.cell_max[1] < a.cell_min[1]
    )


# ----------------------------------------------------------------------------- camera check


def check_camera_colors(colors: MissionColors, source: str) -> None:
    """Refuse colours a camera cannot tell apart by the classifier's metric (raises
    :class:`MissionError`): too many requests, a nominal colour too dark or closer than
    :data:`MIN_SEPARATION` to another or to the wash-out line between ``free`` and another;
    for a calibrated table, a label without an appearance, or two labels whose tolerance
    discs (or a disc and a wash-out line) touch in some region."""
    requests = [n for n, _ in colors.nominal if n != FREE]
    if len(requests) > MAX_CAMERA_COLORS:
        raise MissionError(
            source,
            "[colors]",
            f"{len(requests)} requests, but hue and saturation separate at most "
            f"{MAX_CAMERA_COLORS} projector colours (30 degrees apart on the colour wheel): "
            "a camera cannot classify this floor (planning with `rhtl plan` needs no colours)",
        )
    nominal = dict(colors.nominal)
    names = list(nominal)
    rgb = [nominal[n] for n in names]
    chroma, value = chroma_value_from_rgb(np.array(rgb, dtype=np.float32))
    for name, v, c in zip(names, value, rgb, strict=True):
        if v < MIN_VALUE:
            raise MissionError(
                source,
                f"[colors].{name}",
                f"colour {hex_rgb(c)} is too dark to classify (HSV value {int(v)} < {MIN_VALUE}); "
                "use a brighter colour",
            )
    _check_separation(names, rgb, chroma, [MIN_SEPARATION / 2] * len(names), source, "", "")
    if not colors.calibrated:
        return
    for region in (None, *colors.regions):
        seen = colors.seen_in(region)
        where = f" in region '{region.name}'" if region is not None else ""
        missing = [n for n in names if n not in seen]
        if missing:
            raise MissionError(
                source,
                f"[colors].{missing[0]}",
                f"no seen colour{where} while other labels have one (run `rhtl vision calibrate` "
                "on frames that show every colour)",
            )
        srgb = [seen[n].seen_rgb for n in names]
        schroma, _ = chroma_value_from_rgb(np.array(srgb, dtype=np.float32))
        tolerance = [seen[n].tolerance for n in names]
        _check_separation(names, srgb, schroma, tolerance, source, where, "seen ")


def _check_separation(
    names: Sequence[str],
    rgb: Sequence[RGB],
    chroma: np.ndarray,
    radius: Sequence[float],
    source: str,
    where: str,
    seen: str,
) -> None:
    """Discs of ``radius`` around each chroma must not touch each other nor the band of
    the same width along the wash-out line from ``free`` to another colour (a desaturated
    colour looks like one on the way to white)."""
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            d = float(np.linalg.norm(chroma[i] - chroma[j]))
            if d < radius[i] + radius[j]:
                a, b = (i, j) if names[j] == FREE else (j, i)  # name the request's key
                raise MissionError(
                    source,
                    f"[colors].{names[a]}",
                    f"{seen}colour {hex_rgb(rgb[a])} clashes with '{names[b]}' {hex_rgb(rgb[b])}"
                    f"{where} (hue/saturation distance {d:.2f} < {radius[i] + radius[j]:.2f}; "
                    "brightness alone cannot tell them apart)",
                )
    if FREE not in names:
        return
    f = list(names).index(FREE)
    for i in range(len(names)):
        for j in range(len(names)):
            if FREE in (names[i], names[j]) or i == j:
                continue
            d = segment_distance(chroma[j], chroma[f], chroma[i])
            if d < radius[i] + radius[j]:
                raise MissionError(
                    source,
                    f"[colors].{names[j]}",
                    f"{seen}colour {hex_rgb(rgb[j])} lies near the wash-out line from 'free' to "
                    f"'{names[i]}' {hex_rgb(rgb[i])}{where} (distance {d:.2f} < {radius[i] + radius[j]:.2f}): "
                    "under room light they look alike",
                )
