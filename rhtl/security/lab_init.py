"""``rhtl security init DIR``: write a lab's security material, one directory per role.

Decisions:

* **The CA's private key is not kept.** Zenoh has no certificate revocation, so the way to
  retire a lost or leaked key is a new CA for everyone anyway; a CA key left on disk would
  only be one more thing to steal. To change anything (a new host name, a renewal), run
  ``init --force`` and copy every role's directory again.
* **Nothing is overwritten without ``--force``**: if any role's directory exists, ``init``
  stops before writing a byte. With ``--force`` the new directories are written next to
  the old ones first and swapped in only when all of them are complete.
* Private keys (TLS and MAVLink) are created with mode 0600 and the role directories 0700
  (never world-readable, whatever the umask); certificates and ``zenoh.json5`` are 0644.
* One MAVLink 2 signing key (32 random bytes from :mod:`secrets`, as 64 hex digits) for the
  roles at the ends of the MAVLink link (:data:`~rhtl.security.layout.MAVLINK_ROLES`).
"""

from __future__ import annotations

import datetime
import json
import os
import secrets
import shutil
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path

from rhtl.security import SecurityError
from rhtl.security.certificates import Issued, make_ca, make_role_certificate
from rhtl.security.layout import ROLES, RoleFiles
from rhtl.security.role_material import check_directory
from rhtl.security.session_settings import config_document, session_settings

MAX_DAYS = 3650

_ZENOH_HEADER = """\
// zenoh settings of the {role!r} role (TLS with mutual authentication, deny-by-default access
// rules), written by `rhtl security init`. rhtl processes do not read this file: they build the
// same settings from this directory's certificates when RHTL_SECURITY names the lab directory.
// It is for zenoh tools outside rhtl (zenohd, bridges; add listen/connect endpoints) and for
// review. The file paths are relative: start the tool in this directory.
"""


def _write(path: Path, data: bytes, mode: int) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, mode)
    with os.fdopen(fd, "wb") as f:
        os.fchmod(f.fileno(), mode)  # exactly this mode, whatever the umask
        f.write(data)


def _write_role(
    directory: Path, role: str, ca: Issued, issued: Issued, mavlink_key_hex: str
) -> None:
    files = RoleFiles(directory, role)
    _write(files.ca_cert, ca.cert_pem(), 0o644)
    _write(files.cert, issued.cert_pem(), 0o644)
    _write(files.key, issued.key_pem(), 0o600)
    settings = session_settings(role, files.ca_cert.name, files.cert.name, files.key.name)
    text = _ZENOH_HEADER.format(role=role) + json.dumps(config_document(settings), indent=2)
    _write(files.zenoh_config, (text + "\n").encode(), 0o644)
    if files.mavlink_key is not None:
        _write(files.mavlink_key, (mavlink_key_hex + "\n").encode(), 0o600)


def init_lab(
    lab_dir: Path | str,
    hosts: Mapping[str, Sequence[str]] | None = None,
    days: int = 365,
    force: bool = False,
    now: datetime.datetime | None = None,
) -> list[RoleFiles]:
    """Write a CA and every role's directory under ``lab_dir``; ``hosts`` adds names or
    addresses to a role's certificate (``{"ground": ["10.0.0.2"]}``). Raises
    :class:`SecurityError` for bad options or material in the way (without ``force``)."""
    hosts = dict(hosts or {})
    for role in hosts:
        if role not in ROLES:
            raise SecurityError(f"--host {role}=...: unknown role (expected {', '.join(ROLES)})")
    if not 1 <= days <= MAX_DAYS:
        raise SecurityError(f"--days {days}: expected 1..{MAX_DAYS}")
    lab = Path(lab_dir)
    if lab.exists() and not lab.is_dir():
        raise SecurityError(f"{lab}: exists and is not a directory")
    targets = [RoleFiles.under(lab, role) for role in ROLES]
    in_the_way = [t.directory for t in targets if t.directory.exists() or t.directory.is_symlink()]
    if in_the_way and not force:
        raise SecurityError(
            f"{in_the_way[0]}: exists; refusing to overwrite a lab's security material "
            "(--force replaces it, and every machine then needs its new directory)"
        )
    now = now or datetime.datetime.now(datetime.timezone.utc)
    ca = make_ca(now, days)
    issued = {}
    for role in ROLES:
        try:
            issued[role] = make_role_certificate(ca, role, hosts.get(role, ()), now, days)
        except ValueError as exc:
            raise SecurityError(f"--host {role}=...: {exc}") from None
    mavlink_key_hex = secrets.token_bytes(32).hex()
    lab.mkdir(mode=0o700, parents=True, exist_ok=True)
    check_directory(lab)  # what others may change would not be loaded anyway
    staged: dict[str, Path] = {}
    try:
        for role in ROLES:
            staged[role] = Path(tempfile.mkdtemp(prefix=f".{role}.", dir=lab))  # mode 0700
            _write_role(staged[role], role, ca, issued[role], mavlink_key_hex)
        for target in targets:
            if target.directory.is_symlink() or target.directory.is_file():
                target.directory.unlink()
            elif target.directory.exists():
                shutil.rmtree(target.directory)
            os.rename(staged.pop(target.role), target.directory)
    finally:
        for leftover in staged.values():
            shutil.rmtree(leftover, ignore_errors=True)
    return targets
