"""Loading a role's directory: each way it can be wrong is refused in one line that names
the file and what is wrong; good material gives the zenoh settings."""

from __future__ import annotations

import datetime
import logging
import os
import shutil
from collections.abc import Callable
from pathlib import Path

import pytest
from cryptography.hazmat.primitives import serialization

from rhtl.security import SecurityError
from rhtl.security.certificates import make_ca, make_role_certificate
from rhtl.security.layout import RoleFiles
from rhtl.security.role_material import load_role_security

UTC = datetime.timezone.utc


@pytest.fixture
def lab_copy(lab: Path, tmp_path: Path) -> Path:
    """A copy of the lab that a test may damage (modes preserved)."""
    shutil.copytree(lab, tmp_path / "lab")
    return tmp_path / "lab"


def test_good_material_loads(lab: Path) -> None:
    sec = load_role_security(lab, "ground")
    assert sec.role == "ground"
    assert sec.not_after - datetime.datetime.now(UTC) > datetime.timedelta(days=360)
    settings = sec.zenoh_settings()
    assert settings["transport/link/protocols"] == ["tls"]
    tls = settings["transport/link/tls"]
    assert tls["enable_mtls"] and tls["verify_name_on_connect"]
    assert all(Path(tls[k]).is_absolute() for k in ("root_ca_certificate", "listen_private_key"))
    assert settings["access_control"]["default_permission"] == "deny"
    assert len(sec.mavlink_signing_key()) == 32
    with pytest.raises(SecurityError, match="role 'vision' has no MAVLink signing key"):
        load_role_security(lab, "vision").mavlink_signing_key()


def _rogue_files(rogue_lab: Path, role: str) -> RoleFiles:
    return RoleFiles.under(rogue_lab, role)


def _copy(src: Path, dst: Path) -> None:
    mode = dst.stat().st_mode if dst.exists() else 0o600
    shutil.copyfile(src, dst)
    os.chmod(dst, mode & 0o777)


def _take_over(src: Path, dst: Path, names: tuple[str, ...]) -> None:
    """Copy the files ``names`` of ``src`` over ``dst``'s ground role files, in order."""
    targets = {"cert": "ground.crt", "key": "ground.key", "ca": "ca.crt"}
    for name in names:
        what, _, file = name.partition(":")
        _copy(src / file, dst / "ground" / targets[what])


def _dir_for_file(path: Path) -> None:
    path.unlink()
    path.mkdir()


Damage = Callable[[Path, Path], object]  # (lab copy, rogue lab)

CASES: dict[str, tuple[Damage, str, str]] = {
    # name: (damage, file named in the message, what is wrong)
    "role directory missing": (
        lambda lab, _: shutil.rmtree(lab / "ground"),
        "ground",
        "missing (copy the 'ground' directory that rhtl security init wrote)",
    ),
    "certificate missing": (
        lambda lab, _: (lab / "ground" / "ground.crt").unlink(),
        "ground/ground.crt",
        "missing",
    ),
    "CA certificate missing": (
        lambda lab, _: (lab / "ground" / "ca.crt").unlink(),
        "ground/ca.crt",
        "missing",
    ),
    "key missing": (
        lambda lab, _: (lab / "ground" / "ground.key").unlink(),
        "ground/ground.key",
        "missing",
    ),
    "MAVLink key missing": (
        lambda lab, _: (lab / "ground" / "mavlink-signing.key").unlink(),
        "ground/mavlink-signing.key",
        "missing",
    ),
    "key readable by the group": (
        lambda lab, _: os.chmod(lab / "ground" / "ground.key", 0o640),
        "ground/ground.key",
        "permissions 0640 let other users read this private key (chmod 600 it)",
    ),
    "key readable by everyone": (
        lambda lab, _: os.chmod(lab / "ground" / "ground.key", 0o644),
        "ground/ground.key",
        "permissions 0644 let other users read this private key",
    ),
    "MAVLink key readable by everyone": (
        lambda lab, _: os.chmod(lab / "ground" / "mavlink-signing.key", 0o604),
        "ground/mavlink-signing.key",
        "permissions 0604 let other users read this private key",
    ),
    "CA certificate writable by everyone": (
        lambda lab, _: os.chmod(lab / "ground" / "ca.crt", 0o666),
        "ground/ca.crt",
        "permissions 0666 let other users change it",
    ),
    "role directory writable by everyone": (
        lambda lab, _: os.chmod(lab / "ground", 0o777),
        "ground",
        "permissions 0777 let other users change what is in it (chmod 700 it)",
    ),
    "lab directory writable by the group": (
        lambda lab, _: os.chmod(lab, 0o770),
        "",
        "permissions 0770 let other users change what is in it (chmod 700 it)",
    ),
    "certificate is a directory": (
        lambda lab, _: _dir_for_file(lab / "ground" / "ground.crt"),
        "ground/ground.crt",
        "not a regular file",
    ),
    "another role's certificate and key": (
        lambda lab, _: _take_over(lab, lab, ("cert:vision/vision.crt", "key:vision/vision.key")),
        "ground/ground.crt",
        "the certificate is role 'vision''s, not role 'ground''s",
    ),
    "a certificate of another CA": (
        lambda lab, rogue: _take_over(
            rogue, lab, ("cert:ground/ground.crt", "key:ground/ground.key")
        ),
        "ground/ground.crt",
        "not signed by the CA in",
    ),
    "the CA of another lab": (
        lambda lab, rogue: _copy(rogue / "ground" / "ca.crt", lab / "ground" / "ca.crt"),
        "ground/ground.crt",
        "not signed by the CA in",
    ),
    "a role certificate as the CA": (
        lambda lab, _: _copy(lab / "sitl" / "sitl.crt", lab / "ground" / "ca.crt"),
        "ground/ca.crt",
        "not a certificate authority",
    ),
    "the key of another certificate": (
        lambda lab, _: _copy(lab / "vision" / "vision.key", lab / "ground" / "ground.key"),
        "ground/ground.key",
        "not the private key of ground.crt",
    ),
    "not a certificate": (
        lambda lab, _: (lab / "ground" / "ground.crt").write_text("hello\n"),
        "ground/ground.crt",
        "not a PEM certificate",
    ),
    "two certificates": (
        lambda lab, _: (lab / "ground" / "ca.crt").write_bytes(
            (lab / "ground" / "ca.crt").read_bytes() * 2
        ),
        "ground/ca.crt",
        "expected one certificate, found 2",
    ),
    "an encrypted key": (
        lambda lab, _: _encrypt_key(lab / "ground" / "ground.key"),
        "ground/ground.key",
        "not an unencrypted PEM private key",
    ),
    "a MAVLink key that is not 64 hex digits": (
        lambda lab, _: (lab / "ground" / "mavlink-signing.key").write_text("secret passphrase\n"),
        "ground/mavlink-signing.key",
        "expected 64 hex digits (a 32-byte MAVLink signing key)",
    ),
}


def _encrypt_key(path: Path) -> None:
    key = serialization.load_pem_private_key(path.read_bytes(), password=None)
    path.write_bytes(
        key.private_bytes(
            serialization.Encoding.PEM,
            serialization.PrivateFormat.PKCS8,
            serialization.BestAvailableEncryption(b"pw"),
        )
    )


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_material_is_refused_naming_the_file(
    lab_copy: Path, rogue_lab: Path, case: str
) -> None:
    damage, where, what = CASES[case]
    damage(lab_copy, rogue_lab)
    with pytest.raises(SecurityError) as err:
        load_role_security(lab_copy, "ground")
    message = str(err.value)
    assert message.startswith(f"{lab_copy / where if where else lab_copy}: "), message
    assert what in message, message
    assert "\n" not in message


def test_a_sticky_lab_directory_is_accepted(lab_copy: Path) -> None:
    os.chmod(lab_copy, 0o1777)  # like /tmp: others cannot rename what is ours
    assert load_role_security(lab_copy, "ground").role == "ground"


def test_missing_lab_directory(tmp_path: Path) -> None:
    with pytest.raises(SecurityError, match="no such directory"):
        load_role_security(tmp_path / "nowhere", "ground")


def test_unknown_role(lab: Path) -> None:
    with pytest.raises(SecurityError, match="unknown security role 'planner': expected one of"):
        load_role_security(lab, "planner")


def test_expired_and_not_yet_valid(lab: Path) -> None:
    sec = load_role_security(lab, "ground")
    with pytest.raises(
        SecurityError, match=r"ground/ca\.crt: expired on .* \(run rhtl security init again\)"
    ):
        load_role_security(lab, "ground", now=sec.not_after + datetime.timedelta(days=1))
    with pytest.raises(SecurityError, match=r"ca\.crt: not valid before .* clock right"):
        load_role_security(lab, "ground", now=datetime.datetime(2000, 1, 1, tzinfo=UTC))


def test_role_certificate_expiring_before_the_ca(lab_copy: Path) -> None:
    """A role certificate issued (by the same CA) with a shorter life: its own expiry is
    judged, and a near one is warned about."""
    now = datetime.datetime.now(UTC)
    ca = make_ca(now, 365)
    files = RoleFiles.under(lab_copy, "ground")
    leaf = make_role_certificate(ca, "ground", [], now, 10)
    files.ca_cert.write_bytes(ca.cert_pem())
    files.cert.write_bytes(leaf.cert_pem())
    files.key.write_bytes(leaf.key_pem())
    with pytest.raises(SecurityError, match=r"ground/ground\.crt: expired on"):
        load_role_security(lab_copy, "ground", now=now + datetime.timedelta(days=11))


def test_near_expiry_is_warned_about(lab: Path, caplog: pytest.LogCaptureFixture) -> None:
    sec = load_role_security(lab, "ground")
    with caplog.at_level(logging.WARNING, logger="rhtl.security.role_material"):
        load_role_security(lab, "ground", now=sec.not_after - datetime.timedelta(days=3))
    assert "expires on" in caplog.text and "run rhtl security init again" in caplog.text
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="rhtl.security.role_material"):
        load_role_security(lab, "ground")
    assert caplog.text == ""
