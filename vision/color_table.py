"""The colour table vision classifies against, built from the mission's ``[colors]``.

Colour space: OpenCV HSV, reduced to the **chroma vector** ``s * (cos h, sin h)`` (s the
saturation in 0..1, h the hue angle). A uniform brightness change scales R, G and B
alike and leaves hue and saturation unchanged, so the chroma vector does not move when the
projectors dim, the camera's gain changes or the illumination has a gradient; only noise
in dark pixels moves it. Whites and greys (the free floor) sit at the origin.

Because brightness is discarded, two colours that differ only in brightness cannot be
told apart: the table refuses colours whose chroma vectors are closer than
``MIN_SEPARATION`` (a "clash", naming both and the ``[colors]`` key), and colours too
dark to classify (value below ``MIN_VALUE``) since they are hard to tell from a shadow
or a grid line.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from rhtl.mission import RGB, Mission

MIN_SEPARATION = 0.3  # chroma-vector distance between any two colours of the table
MIN_VALUE = 80  # HSV value (0..255) of every colour of the table
FREE = "free"
UNKNOWN = "unknown"


class ColorTableError(ValueError):
    """A colour table the classifier cannot use; ``str()`` names the colours and key."""


def chroma_from_bgr(bgr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Chroma vectors (..., 2) and HSV values (...) in 0..255 of uint8 BGR pixels (..., 3)."""
    flat = np.ascontiguousarray(bgr, dtype=np.uint8).reshape(-1, 1, 3)
    hsv = cv2.cvtColor(flat, cv2.COLOR_BGR2HSV).reshape(-1, 3).astype(np.float32)
    angle = hsv[:, 0] * (np.pi / 90.0)  # OpenCV hue is 0..179 for 0..358 degrees
    sat = hsv[:, 1] / 255.0
    chroma = np.stack([sat * np.cos(angle), sat * np.sin(angle)], axis=1)
    shape = bgr.shape[:-1]
    return chroma.reshape(*shape, 2), hsv[:, 2].reshape(shape)


@dataclass(frozen=True)
class ColorTable:
    """Label names (``free`` included), their RGB, their chroma vectors, and which
    labels are avoidance requests."""

    names: tuple[str, ...]
    rgb: tuple[RGB, ...]
    chroma: np.ndarray  # (K, 2)
    avoid: frozenset[str]
    source: str = "<table>"

    @classmethod
    def from_mission(cls, mission: Mission) -> ColorTable:
        return cls.from_rgb(mission.color_table, avoid=mission.spec.avoid, source=mission.source)

    @classmethod
    def from_rgb(
        cls,
        table_rgb: dict[str, RGB],
        avoid: tuple[str, ...] | frozenset[str] = (),
        source: str = "<table>",
    ) -> ColorTable:
        if FREE not in table_rgb:
            raise ColorTableError(f"{source}: [colors]: no colour for the free floor ('free')")
        names = tuple(table_rgb)
        rgb = tuple(tuple(int(c) for c in table_rgb[n]) for n in names)
        bgr = np.array([[c[2], c[1], c[0]] for c in rgb], dtype=np.uint8)
        chroma, value = chroma_from_bgr(bgr)
        for name, v, c in zip(names, value, rgb, strict=True):
            if v < MIN_VALUE:
                raise ColorTableError(
                    f"{source}: [colors].{name}: colour {_hex(c)} is too dark to classify "
                    f"(HSV value {int(v)} < {MIN_VALUE}); use a brighter colour"
                )
        for i in range(len(names)):
            for j in range(i + 1, len(names)):
                d = float(np.linalg.norm(chroma[i] - chroma[j]))
                if d < MIN_SEPARATION:
                    a, b = (i, j) if names[j] == FREE else (j, i)  # name the request's key
                    raise ColorTableError(
                        f"{source}: [colors].{names[a]}: colour {_hex(rgb[a])} clashes with "
                        f"'{names[b]}' {_hex(rgb[b])} (hue/saturation distance {d:.2f} < "
                        f"{MIN_SEPARATION}; brightness alone cannot tell them apart)"
                    )
        free_i = names.index(FREE)
        for i in range(len(names)):
            for j in range(len(names)):
                if FREE in (names[i], names[j]) or i == j:
                    continue
                d = _segment_distance(chroma[j], chroma[free_i], chroma[i])
                if d < MIN_SEPARATION:
                    raise ColorTableError(
                        f"{source}: [colors].{names[j]}: colour {_hex(rgb[j])} lies near the "
                        f"wash-out line from 'free' to '{names[i]}' {_hex(rgb[i])} (distance "
                        f"{d:.2f} < {MIN_SEPARATION}): under room light they look alike"
                    )
        missing = set(avoid) - set(names)
        if missing:
            raise ColorTableError(
                f"{source}: [colors]: no colour for avoided request(s) {sorted(missing)}"
            )
        return cls(
            names=names,
            rgb=rgb,  # type: ignore[arg-type]
            chroma=chroma.astype(np.float32),
            avoid=frozenset(avoid),
            source=source,
        )

    @property
    def free_index(self) -> int:
        return self.names.index(FREE)

    @property
    def min_separation(self) -> float:
        k = len(self.names)
        d = [
            float(np.linalg.norm(self.chroma[i] - self.chroma[j]))
            for i in range(k)
            for j in range(i + 1, k)
        ]
        return min(d) if d else 2.0


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    v = b - a
    t = float(np.clip(np.dot(p - a, v) / max(float(np.dot(v, v)), 1e-12), 0.0, 1.0))
    return float(np.linalg.norm(p - a - t * v))


def washout_labels(
    chroma: np.ndarray, table: ColorTable, free_radius: float | np.ndarray, tolerance: float
) -> np.ndarray:
    """Label indices (N,) of chroma vectors (N, 2) under the wash-out model, -1 for none.

    Room light mixed into a projected colour moves its chroma along the segment from the
    free floor's chroma to the pure colour. A vector within ``free_radius`` of the free
    chroma (a scalar or one radius per vector) is free; otherwise it takes the colour whose segment is nearest, if nearer
    than ``tolerance``."""
    cf = table.chroma[table.free_index]
    rel = chroma - cf  # (N, 2)
    out = np.full(len(chroma), -1, dtype=np.intp)
    free = np.linalg.norm(rel, axis=1) < free_radius
    others = [i for i in range(len(table.names)) if i != table.free_index]
    if others:
        v = table.chroma[others] - cf  # (K', 2)
        t = np.clip((rel @ v.T) / np.maximum((v * v).sum(axis=1), 1e-12), 0.0, 1.0)  # (N, K')
        d = np.linalg.norm(rel[:, None, :] - t[..., None] * v[None], axis=2)
        best = d.argmin(axis=1)
        ok = d[np.arange(len(chroma)), best] < tolerance
        out[ok] = np.asarray(others)[best[ok]]
    out[free] = table.free_index
    return out


def _hex(rgb: RGB | tuple[int, ...]) -> str:
    return "#{:02x}{:02x}{:02x}".format(*rgb)
