"""Motion-capture source URLs: one grammar for ``rhtl run --mocap`` and ``rhtl mocap-bridge``.

    natnet://MOTIVE_IP[?rigid_body=N&local=THIS_IP&up_axis=y|z&unicast=1]   (OptiTrack)
    optitrack://MOTIVE_IP?object=NAME[&up_axis=y|z]                          (OptiTrack)
    vicon://HOST[:PORT]?object=NAME                                           (Vicon)
    qualisys://HOST[:PORT]?object=NAME                                        (Qualisys QTM)
    vrpn://HOST[:PORT]?object=NAME[&up_axis=y|z]                              (any VRPN server)
    mock://?object=NAME&pose=x,y,z,qw,qx,qy,qz[&rate=HZ&up_axis=y|z]          (tests)

``natnet://`` uses the pure-Python ``natnet`` client (extra ``rhtl[natnet]``): it serves
OptiTrack best (a connect timeout, unicast, a tracking-valid flag, numeric ids). The others
go through libmotioncapture's Python bindings (extra ``rhtl[motioncapture]``), whose
``optitrack`` back-end needs Motive to stream multicast and drops untracked bodies.

**Axes.** Poses leave the bridge in ENU (metres) with the body in FLU
(:func:`rhtl.frames.mocap_pose_to_enu`). Per system:

* NatNet / OptiTrack: Motive streams its own axes, **Y up by default** (``up_axis=y``:
  (x, y, z) -> ENU (x, -z, y)); with Motive's streaming "Up Axis" set to Z, ``up_axis=z``
  (identity). The rigid body's axes are the world's when the body was created in Motive
  with the vehicle level and facing +x, so the same map turns its attitude into FLU.
* Vicon: libmotioncapture sets the DataStream SDK's axis mapping to (forward, left, up):
  Z up, metres, always; no ``up_axis``. Create the object with the vehicle facing +x.
* Qualisys: QTM's calibrated global frame (Z up by default), metres; the attitude is built
  from QTM's default Euler definition, so keep it in QTM's 6DOF settings; no ``up_axis``.
* VRPN: whatever the server streams: Z up for Vicon Tracker and QTM (the default,
  ``up_axis=z``), Y up for Motive's VRPN unless its Up Axis is Z (``up_axis=y``).
* mock: as given (Z up), or ``up_axis=y`` to exercise the Y-up map.

A bad URL raises :class:`MocapUrlError` naming the URL and what was expected; a system
whose Python package is missing is refused by :func:`require_extra` with the ``pip
install`` that fixes it, before anything starts.
"""

from __future__ import annotations

import importlib
import math
from dataclasses import dataclass
from urllib.parse import parse_qs, urlsplit

from rhtl.errors import RhtlError


class MocapUrlError(RhtlError, ValueError):
    """A motion-capture URL that is not valid, or whose extra is not installed."""


@dataclass(frozen=True)
class MocapSystem:
    name: str
    extra: str  # the pip extra that brings its package
    module: str  # the Python package the bridge imports
    params: frozenset[str]
    up_axes: tuple[str, ...]  # allowed up axes, the default first
    object_key: str = "object"
    needs_host: bool = True


SYSTEMS: dict[str, MocapSystem] = {
    s.name: s
    for s in (
        MocapSystem(
            "natnet",
            "natnet",
            "natnet",
            frozenset({"rigid_body", "local", "up_axis", "unicast"}),
            ("y", "z"),
            object_key="rigid_body",
        ),
        MocapSystem(
            "optitrack",
            "motioncapture",
            "motioncapture",
            frozenset({"object", "up_axis"}),
            ("y", "z"),
        ),
        MocapSystem(
            "vicon", "motioncapture", "motioncapture", frozenset({"object", "up_axis"}), ("z",)
        ),
        MocapSystem(
            "qualisys", "motioncapture", "motioncapture", frozenset({"object", "up_axis"}), ("z",)
        ),
        MocapSystem(
            "vrpn", "motioncapture", "motioncapture", frozenset({"object", "up_axis"}), ("z", "y")
        ),
        MocapSystem(
            "mock",
            "motioncapture",
            "motioncapture",
            frozenset({"object", "pose", "rate", "up_axis"}),
            ("z", "y"),
            needs_host=False,
        ),
    )
}
FORMS = (
    "natnet://HOST[?rigid_body=N&local=IP&up_axis=y|z&unicast=1], optitrack://HOST?object=NAME, "
    "vicon://HOST?object=NAME, qualisys://HOST?object=NAME, vrpn://HOST?object=NAME "
    "or mock://?object=NAME&pose=x,y,z,qw,qx,qy,qz"
)


@dataclass(frozen=True)
class MocapUrl:
    """A parsed motion-capture source."""

    url: str
    system: MocapSystem
    host: str
    port: int | None
    body: str  # rigid-body name (libmotioncapture) or streaming id (NatNet)
    up_axis: str
    local: str = "127.0.0.1"  # NatNet: this machine's address on Motive's network
    unicast: bool = False  # NatNet
    pose: tuple[float, ...] = ()  # mock: x, y, z, qw, qx, qy, qz
    rate_hz: int = 100  # mock

    def __str__(self) -> str:
        return self.url


def parse_mocap_url(url: str, what: str = "--mocap") -> MocapUrl:
    """Parse a motion-capture URL (see the module docstring); raises :class:`MocapUrlError`."""
    text = url.strip()
    try:
        parts = urlsplit(text)
        port = parts.port
    except ValueError as exc:
        raise MocapUrlError(f"{what} {url!r}: {exc}; expected {FORMS}") from None
    system = SYSTEMS.get(parts.scheme)
    if system is None or "://" not in text:
        raise MocapUrlError(f"{what} {url!r}: expected {FORMS}")
    host = parts.hostname or ""
    if system.needs_host and not host:
        raise MocapUrlError(f"{what} {url!r}: no host (expected {system.name}://HOST...)")
    if port is not None and system.name in ("natnet", "optitrack"):
        raise MocapUrlError(
            f"{what} {url!r}: {system.name} takes no port (Motive's command port is 1510)"
        )
    query = parse_qs(parts.query, keep_blank_values=True)
    for key, values in query.items():
        if key not in system.params:
            raise MocapUrlError(
                f"{what} {url!r}: unknown parameter {key!r} (expected {', '.join(sorted(system.params))})"
            )
        if len(values) > 1:
            raise MocapUrlError(f"{what} {url!r}: parameter {key!r} given twice")
    q = {k: v[0] for k, v in query.items()}
    up = q.get("up_axis", system.up_axes[0])
    if up not in system.up_axes:
        raise MocapUrlError(
            f"{what} {url!r}: up_axis={up!r}: {system.name} streams "
            + ("Z up only (no up_axis)" if system.up_axes == ("z",) else "up_axis=y or z")
        )
    body = q.get(system.object_key, "1" if system.name == "natnet" else "")
    if not body:
        raise MocapUrlError(
            f"{what} {url!r}: which rigid body? add ?{system.object_key}=NAME (as named in the "
            f"{system.name} software)"
        )
    if system.name == "natnet" and not body.isdigit():
        raise MocapUrlError(
            f"{what} {url!r}: rigid_body={body!r}: expected Motive's streaming id (a number)"
        )
    pose: tuple[float, ...] = ()
    rate = 100
    if system.name == "mock":
        try:
            pose = tuple(float(v) for v in q.get("pose", "").split(","))
        except ValueError:
            pose = ()
        if (
            len(pose) != 7
            or not all(map(math.isfinite, pose))
            or sum(c * c for c in pose[3:]) < 1e-12
        ):
            raise MocapUrlError(
                f"{what} {url!r}: pose: expected x,y,z,qw,qx,qy,qz (a non-zero quaternion)"
            )
        try:
            rate = int(q.get("rate", "100"))
        except ValueError:
            rate = 0
        if not 1 <= rate <= 1000:
            raise MocapUrlError(f"{what} {url!r}: rate: expected an integer 1..1000 (Hz)")
    unicast = q.get("unicast") in ("1", "true", "yes", "")
    return MocapUrl(
        url=text,
        system=system,
        host=host,
        port=port,
        body=body,
        up_axis=up,
        local=q.get("local", "127.0.0.1"),
        unicast=unicast,
        pose=pose,
        rate_hz=rate,
    )


def require_extra(source: MocapUrl, what: str = "--mocap") -> None:
    """Refuse a source whose Python package cannot be imported, naming the ``pip install``
    (an import, not a look-up: a broken install is refused too)."""
    try:
        importlib.import_module(source.system.module)
    except ImportError:
        raise MocapUrlError(
            f"{what} {source.url!r}: {source.system.name} needs the '{source.system.module}' "
            f"package, which is not installed: pip install 'rhtl[{source.system.extra}]'"
        ) from None
