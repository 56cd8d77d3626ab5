"""Camera calibration files: OpenCV ``FileStorage`` YAML/XML and ROS ``camera_info`` YAML
into a :class:`rhtl.camera_model.CameraModel`.

OpenCV's calibration sample (``samples/cpp/calibration.cpp``) writes ``camera_matrix``,
``distortion_coefficients``, ``image_width`` and ``image_height``; ROS's
``camera_calibration`` writes the same keys as plain YAML maps (``rows``, ``cols``,
``data``) plus ``distortion_model`` (``plumb_bob`` or ``rational_polynomial``; fisheye
``equidistant`` is refused). A few common spellings of the keys are accepted too. Both are
read with OpenCV's own ``cv2.FileStorage`` (imported here only, so missions without a
calibration file never load OpenCV).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from rhtl.camera_model import CameraModel, CameraModelError
from rhtl.messages import CameraIntrinsics

ROS_MODELS = ("plumb_bob", "rational_polynomial")

_MATRIX_KEYS = ("camera_matrix", "cameraMatrix", "CameraMatrix", "K")
_DIST_KEYS = ("distortion_coefficients", "dist_coeffs", "distCoeffs", "DistortionCoefficients", "D")
_WIDTH_KEYS = ("image_width", "imageWidth", "ImageWidth")
_HEIGHT_KEYS = ("image_height", "imageHeight", "ImageHeight")
_SIZE_KEYS = ("image_size", "imageSize", "cameraResolution")


def read_calibration_file(path: str | Path) -> CameraModel:
    """A camera model from an OpenCV ``FileStorage`` YAML/XML file (``camera_matrix``,
    ``distortion_coefficients``, ``image_width``/``image_height``, as OpenCV's calibration
    sample writes them) or a ROS ``camera_info`` YAML (the same keys, plus
    ``distortion_model``). Raises :class:`CameraModelError` naming the file and the key."""
    import cv2

    p = Path(path)
    where = str(p)
    if not p.is_file():
        raise CameraModelError(f"{where}: no such file")
    old = cv2.utils.logging.getLogLevel()
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)
    try:
        fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError):
        raise CameraModelError(
            f"{where}: not an OpenCV FileStorage (YAML/XML) or ROS camera_info file"
        ) from None
    finally:
        cv2.utils.logging.setLogLevel(old)
    try:
        if not fs.isOpened():
            raise CameraModelError(f"{where}: cannot be read as YAML or XML")
        root = fs.root()
        model_name = _node(root, ("distortion_model",))
        if model_name is not None:
            name = model_name.string()
            if name not in ROS_MODELS:
                raise CameraModelError(
                    f"{where}: distortion_model {name!r}: expected {' or '.join(ROS_MODELS)} "
                    "(fisheye/equidistant lenses are not supported)"
                )
        k = _matrix(root, _MATRIX_KEYS, where, "camera_matrix (3x3)")
        if k.shape != (3, 3) or k[2, 2] == 0 or k[0, 1] != 0:
            raise CameraModelError(
                f"{where}: camera_matrix: expected a 3x3 matrix [fx 0 cx; 0 fy cy; 0 0 1] "
                f"without skew, got {k.tolist()}"
            )
        k = k / k[2, 2]
        dist_node = _node(root, _DIST_KEYS)
        dist = (
            tuple(float(x) for x in _matrix(root, _DIST_KEYS, where, "").ravel())
            if dist_node is not None
            else ()
        )
        width, height = _size(root, where)
        if not any(dist):
            dist = ()
        model = CameraModel(
            CameraIntrinsics(
                width, height, float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2])
            ),
            dist,
            where,
        )
        _ = model.max_radius
        return model
    finally:
        fs.release()


def _node(root: Any, keys: Sequence[str]) -> Any:
    for key in keys:
        node = root.getNode(key)
        if not node.empty() and not node.isNone():
            return node
    return None


def _matrix(root: Any, keys: Sequence[str], where: str, what: str) -> np.ndarray:
    node = _node(root, keys)
    if node is None:
        raise CameraModelError(
            f"{where}: no {what or keys[0]} (expected one of: {', '.join(keys)})"
        )
    key = node.name()
    fields = set(node.keys()) if node.isMap() else set()
    if "data" in fields:
        data = node.getNode("data")
        if data.isSeq():
            values = [data.at(i).real() for i in range(data.size())]
            rows = int(node.getNode("rows").real()) if "rows" in fields else 1
            cols = int(node.getNode("cols").real()) if "cols" in fields else len(values)
            if rows * cols != len(values):
                raise CameraModelError(f"{where}: {key}: {rows}x{cols} with {len(values)} values")
            return np.array(values, dtype=float).reshape(rows, cols)
        mat = node.mat()
    elif node.isSeq():
        mat = np.array([node.at(i).real() for i in range(node.size())], dtype=float)
        mat = mat.reshape(3, 3) if mat.size == 9 and key in _MATRIX_KEYS else mat
    else:
        mat = node.mat()
    if mat is None:
        raise CameraModelError(f"{where}: {key}: expected a matrix")
    arr = np.asarray(mat, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise CameraModelError(f"{where}: {key}: not all values are finite")
    return arr


def _size(root: Any, where: str) -> tuple[int, int]:
    w, h = _node(root, _WIDTH_KEYS), _node(root, _HEIGHT_KEYS)
    if w is not None and h is not None:
        size = (w.real(), h.real())
    else:
        node = _node(root, _SIZE_KEYS)
        if node is None or not node.isSeq() or node.size() != 2:
            raise CameraModelError(
                f"{where}: no image size (expected image_width and image_height, or image_size [w, h]): "
                "intrinsics mean nothing without the resolution they were calibrated at"
            )
        size = (node.at(0).real(), node.at(1).real())
    if not all(float(s).is_integer() and s >= 8 for s in size):
        raise CameraModelError(f"{where}: image size {list(size)}: expected whole pixels >= 8")
    return int(size[0]), int(size[1])
