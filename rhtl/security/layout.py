"""The roles of a lab and the files each role's directory holds.

``rhtl security init DIR`` writes one directory per role, ``DIR/<role>/``, which is all a
machine running that role needs (copy it whole, keeping its name)::

    DIR/<role>/ca.crt               the lab's certificate authority (public)
    DIR/<role>/<role>.crt           the role's certificate, CN ``rhtl-<role>``
    DIR/<role>/<role>.key           its private key (0600)
    DIR/<role>/zenoh.json5          the role's zenoh TLS and access-control settings
    DIR/<role>/mavlink-signing.key  ground, onboard and sitl only: 64 hex digits (0600)

The roles are the keys of :func:`rhtl.keys.role_traffic`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from rhtl import keys

ROLES: tuple[str, ...] = tuple(keys.role_traffic())
# the processes at either end of the MAVLink link: the flight interface (inside ``rhtl run``
# until it becomes its own process, and ``rhtl fly``) and the SITL's autopilot
MAVLINK_ROLES: tuple[str, ...] = ("ground", "onboard", "sitl")
CN_PREFIX = "rhtl-"


def common_name(role: str) -> str:
    """The certificate common name of ``role``: what the access rules match."""
    return CN_PREFIX + role


def role_of_common_name(cn: str) -> str | None:
    """The role a certificate common name stands for, or None if it is no rhtl role's."""
    role = cn[len(CN_PREFIX) :] if cn.startswith(CN_PREFIX) else ""
    return role if role in ROLES else None


@dataclass(frozen=True)
class RoleFiles:
    """Where one role's files are, inside ``DIR/<role>/``."""

    directory: Path
    role: str

    @classmethod
    def under(cls, lab_dir: Path, role: str) -> RoleFiles:
        return cls(Path(lab_dir) / role, role)

    @property
    def ca_cert(self) -> Path:
        return self.directory / "ca.crt"

    @property
    def cert(self) -> Path:
        return self.directory / f"{self.role}.crt"

    @property
    def key(self) -> Path:
        return self.directory / f"{self.role}.key"

    @property
    def zenoh_config(self) -> Path:
        return self.directory / "zenoh.json5"

    @property
    def mavlink_key(self) -> Path | None:
        return self.directory / "mavlink-signing.key" if self.role in MAVLINK_ROLES else None
