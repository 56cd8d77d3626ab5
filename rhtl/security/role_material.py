"""Load a role's security material from ``DIR/<role>/`` and check it before anything starts.

:func:`load_role_security` refuses, with a :class:`~rhtl.security.SecurityError` naming the
file and what is wrong, when:

* the directory or a file is missing, or a file is not a regular file;
* a private key (the TLS key, the MAVLink signing key) can be read by group or others
  (``chmod 600``, as ssh demands), or the lab directory, the role's directory or any file
  can be written by them (they could swap the CA: trust comes from the directory itself);
* ``ca.crt`` is not a certificate authority, or is not valid now;
* the role's certificate is not signed by that CA, is not valid now (expired or not yet
  valid), lacks the serverAuth/clientAuth usages zenoh needs, or is another role's
  (its common name must be ``rhtl-<role>``);
* the private key is not an unencrypted PEM key, or not the certificate's;
* the MAVLink signing key is not 64 hex digits.

A certificate that expires within :data:`EXPIRY_WARNING` is accepted with a warning in the
log. The zenoh settings (:meth:`RoleSecurity.zenoh_settings`) are built here from these
files and :func:`rhtl.keys.role_traffic`, not read from ``zenoh.json5``: that file is the
same configuration written out for zenoh tools outside rhtl and for review.
"""

from __future__ import annotations

import datetime
import logging
import re
import stat
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cryptography import x509
from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import serialization
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from rhtl.security import SecurityError
from rhtl.security.layout import ROLES, RoleFiles, common_name, role_of_common_name
from rhtl.security.session_settings import session_settings

log = logging.getLogger(__name__)

EXPIRY_WARNING = datetime.timedelta(days=30)
_HEX_KEY_RE = re.compile(r"^[0-9a-fA-F]{64}$")


@dataclass(frozen=True)
class RoleSecurity:
    """A role's checked security material."""

    role: str
    files: RoleFiles
    not_after: datetime.datetime  # when the role's certificate (or the CA) expires

    def zenoh_settings(self) -> dict[str, Any]:
        """``{zenoh key path: value}`` for mutual TLS and the role's access rules."""
        f = self.files
        return session_settings(
            self.role, str(f.ca_cert.resolve()), str(f.cert.resolve()), str(f.key.resolve())
        )

    def mavlink_signing_key(self) -> bytes:
        """The 32-byte MAVLink 2 signing key (ground, onboard and sitl roles)."""
        if self.files.mavlink_key is None:
            raise SecurityError(f"role {self.role!r} has no MAVLink signing key")
        return bytes.fromhex(self.files.mavlink_key.read_text(encoding="ascii").strip())


def _mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def check_directory(path: Path) -> None:
    """Refuse a directory other users may change (they could swap the CA certificate or a
    whole role directory), unless it is sticky like ``/tmp``."""
    st = path.stat()
    if st.st_mode & 0o022 and not st.st_mode & stat.S_ISVTX:
        raise SecurityError(
            f"{path}: permissions {stat.S_IMODE(st.st_mode):04o} let other users change "
            "what is in it (chmod 700 it)"
        )


def _check_file(path: Path, *, secret: bool) -> None:
    if not path.exists():
        raise SecurityError(f"{path}: missing")
    if not path.is_file():
        raise SecurityError(f"{path}: not a regular file")
    mode = _mode(path)
    if secret and mode & 0o077:
        raise SecurityError(
            f"{path}: permissions {mode:04o} let other users read this private key (chmod 600 it)"
        )
    if mode & 0o022:
        raise SecurityError(f"{path}: permissions {mode:04o} let other users change it")


def _load_cert(path: Path) -> x509.Certificate:
    try:
        certs = x509.load_pem_x509_certificates(path.read_bytes())
    except ValueError:
        raise SecurityError(f"{path}: not a PEM certificate") from None
    if len(certs) != 1:
        raise SecurityError(f"{path}: expected one certificate, found {len(certs)}")
    return certs[0]


def _check_validity(path: Path, cert: x509.Certificate, now: datetime.datetime) -> None:
    if now < cert.not_valid_before_utc:
        raise SecurityError(
            f"{path}: not valid before {cert.not_valid_before_utc:%Y-%m-%d %H:%M} UTC "
            "(is this machine's clock right?)"
        )
    if now > cert.not_valid_after_utc:
        raise SecurityError(
            f"{path}: expired on {cert.not_valid_after_utc:%Y-%m-%d %H:%M} UTC "
            "(run rhtl security init again)"
        )


def _extension(cert: x509.Certificate, kind: type[x509.ExtensionType]) -> Any:
    try:
        return cert.extensions.get_extension_for_class(kind).value
    except x509.ExtensionNotFound:
        return None


def _check_ca(path: Path, ca: x509.Certificate, now: datetime.datetime) -> None:
    constraints = _extension(ca, x509.BasicConstraints)
    if constraints is None or not constraints.ca:
        raise SecurityError(f"{path}: not a certificate authority (basicConstraints CA:TRUE)")
    _check_validity(path, ca, now)


def _check_role_cert(
    path: Path, cert: x509.Certificate, ca: x509.Certificate, role: str, now: datetime.datetime
) -> None:
    cns = cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)
    cn = str(cns[0].value) if cns else ""
    if cn != common_name(role):
        other = role_of_common_name(cn)
        what = f"role {other!r}'s" if other else f"no rhtl role's (CN {cn!r})"
        raise SecurityError(f"{path}: the certificate is {what}, not role {role!r}'s")
    try:
        cert.verify_directly_issued_by(ca)
    except (ValueError, TypeError, InvalidSignature):
        raise SecurityError(f"{path}: not signed by the CA in {path.parent / 'ca.crt'}") from None
    _check_validity(path, cert, now)
    usages = _extension(cert, x509.ExtendedKeyUsage)
    needed = {ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH}
    if usages is not None and not needed <= set(usages):
        raise SecurityError(
            f"{path}: extended key usage must include serverAuth and clientAuth "
            "(every rhtl process both listens and connects)"
        )


def _check_key(path: Path, cert: x509.Certificate) -> None:
    try:
        key = serialization.load_pem_private_key(path.read_bytes(), password=None)
    except (ValueError, TypeError):
        raise SecurityError(f"{path}: not an unencrypted PEM private key") from None
    spki = serialization.Encoding.DER, serialization.PublicFormat.SubjectPublicKeyInfo
    if key.public_key().public_bytes(*spki) != cert.public_key().public_bytes(*spki):
        raise SecurityError(f"{path}: not the private key of {path.with_suffix('.crt').name}")


def _check_mavlink_key(path: Path) -> None:
    _check_file(path, secret=True)
    if not _HEX_KEY_RE.match(path.read_text(encoding="ascii", errors="replace").strip()):
        raise SecurityError(f"{path}: expected 64 hex digits (a 32-byte MAVLink signing key)")


def load_role_security(
    lab_dir: Path | str, role: str, now: datetime.datetime | None = None
) -> RoleSecurity:
    """Check ``lab_dir/<role>/`` and return its material; raises :class:`SecurityError`.
    ``now`` (UTC, default the wall clock) is when validity is judged."""
    if role not in ROLES:
        raise SecurityError(f"unknown security role {role!r}: expected one of {', '.join(ROLES)}")
    now = now or datetime.datetime.now(datetime.timezone.utc)
    lab = Path(lab_dir)
    if not lab.is_dir():
        raise SecurityError(f"{lab}: no such directory (rhtl security init {lab} makes one)")
    check_directory(lab)
    files = RoleFiles.under(lab, role)
    if not files.directory.is_dir():
        raise SecurityError(
            f"{files.directory}: missing (copy the {role!r} directory that rhtl security init wrote)"
        )
    check_directory(files.directory)
    for path in (files.ca_cert, files.cert):
        _check_file(path, secret=False)
    _check_file(files.key, secret=True)
    ca = _load_cert(files.ca_cert)
    _check_ca(files.ca_cert, ca, now)
    cert = _load_cert(files.cert)
    _check_role_cert(files.cert, cert, ca, role, now)
    _check_key(files.key, cert)
    if files.mavlink_key is not None:
        _check_mavlink_key(files.mavlink_key)
    not_after = min(cert.not_valid_after_utc, ca.not_valid_after_utc)
    if not_after - now < EXPIRY_WARNING:
        log.warning(
            "%s: the %s certificate expires on %s UTC: run rhtl security init again before then",
            files.cert,
            role,
            f"{not_after:%Y-%m-%d %H:%M}",
        )
    return RoleSecurity(role=role, files=files, not_after=not_after)
