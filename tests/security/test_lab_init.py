"""``rhtl security init``: what it writes, with which permissions, and what refuses.

Oracles that are not our code: ``openssl verify`` with the TLS server and client purposes
checks the chain and the key usages; zenoh's own rustls accepts or refuses a listener by
the names in its certificate (``--host``).
"""

from __future__ import annotations

import os
import shutil
import stat
import subprocess
import sys
from contextlib import ExitStack
from pathlib import Path
from typing import Any

import pytest
import zenoh
from cryptography import x509
from cryptography.exceptions import InvalidSignature
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID
from security_peers import attacker_session, lab_session

from rhtl import keys
from rhtl.processes import free_tcp_port
from rhtl.security import SecurityError
from rhtl.security.lab_init import init_lab
from rhtl.security.layout import MAVLINK_ROLES, ROLES, RoleFiles

ROOT = Path(__file__).resolve().parents[2]


def _mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def _cert(path: Path) -> x509.Certificate:
    return x509.load_pem_x509_certificate(path.read_bytes())


def test_every_role_gets_its_files_with_safe_permissions(tmp_path: Path) -> None:
    old = os.umask(0)  # a careless umask must not make keys readable
    try:
        init_lab(tmp_path / "lab")
    finally:
        os.umask(old)
    assert sorted(p.name for p in (tmp_path / "lab").iterdir()) == sorted(ROLES)
    assert set(ROLES) == {"ground", "onboard", "vision", "mocap", "camera", "sitl", "test"}
    mavlink_keys = set()
    for role in ROLES:
        f = RoleFiles.under(tmp_path / "lab", role)
        assert _mode(f.directory) == 0o700
        assert _mode(f.key) == 0o600
        assert _mode(f.cert) == 0o644 and _mode(f.ca_cert) == 0o644
        assert _mode(f.zenoh_config) == 0o644
        names = {p.name for p in f.directory.iterdir()}
        if role in MAVLINK_ROLES:
            assert f.mavlink_key is not None and _mode(f.mavlink_key) == 0o600
            text = f.mavlink_key.read_text().strip()
            assert len(bytes.fromhex(text)) == 32
            mavlink_keys.add(text)
            assert "mavlink-signing.key" in names
        else:
            assert "mavlink-signing.key" not in names
    assert len(mavlink_keys) == 1  # both ends of the link share it
    assert [p for p in (tmp_path / "lab").iterdir() if p.name.startswith(".")] == []


def test_certificates_are_what_zenoh_needs(lab: Path) -> None:
    ca = _cert(RoleFiles.under(lab, "ground").ca_cert)
    assert ca.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    ca_usage = ca.extensions.get_extension_for_class(x509.KeyUsage).value
    assert ca_usage.key_cert_sign and ca_usage.crl_sign
    for role in ROLES:
        f = RoleFiles.under(lab, role)
        assert f.ca_cert.read_bytes() == RoleFiles.under(lab, "ground").ca_cert.read_bytes()
        cert = _cert(f.cert)
        cn = cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value
        assert cn == f"rhtl-{role}" and "." not in cn
        eku = cert.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value
        assert {ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH} <= set(eku)
        assert not cert.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
        san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
        assert "localhost" in san.get_values_for_type(x509.DNSName)
        assert {str(ip) for ip in san.get_values_for_type(x509.IPAddress)} >= {"127.0.0.1", "::1"}
        validity = cert.not_valid_after_utc - cert.not_valid_before_utc
        assert 364 <= validity.days <= 366


@pytest.mark.skipif(shutil.which("openssl") is None, reason="openssl is not installed")
@pytest.mark.parametrize("purpose", ["sslserver", "sslclient"])
def test_openssl_verifies_every_role_certificate(lab: Path, purpose: str) -> None:
    for role in ROLES:
        f = RoleFiles.under(lab, role)
        out = subprocess.run(
            ["openssl", "verify", "-purpose", purpose, "-CAfile", str(f.ca_cert), str(f.cert)],
            capture_output=True,
            text=True,
        )
        assert out.returncode == 0 and out.stdout.strip().endswith(": OK"), out.stdout + out.stderr


def test_another_lab_is_another_ca(lab: Path, rogue_lab: Path) -> None:
    ours, theirs = (RoleFiles.under(d, "mocap") for d in (lab, rogue_lab))
    assert ours.ca_cert.read_bytes() != theirs.ca_cert.read_bytes()
    with pytest.raises((ValueError, InvalidSignature)):
        _cert(theirs.cert).verify_directly_issued_by(_cert(ours.ca_cert))


def _client_connects(lab: Path, listen: str, connect: str, listener_config: Any = None) -> bool:
    """Whether a zenoh client with the mocap certificate connects to the ground station's
    listener (a client's open fails unless it connects; rustls checks the dialled name
    against the listener's SANs)."""
    with ExitStack() as stack:
        stack.enter_context(
            zenoh.open(listener_config)
            if listener_config
            else lab_session(lab, "ground", listen=[listen])
        )
        mocap = RoleFiles.under(lab, "mocap")
        try:
            stack.enter_context(attacker_session(connect=[connect], files=mocap, mode="client"))
        except zenoh.ZError:
            return False
        return True


def _listener_reachable(lab: Path, host: str) -> bool:
    port = free_tcp_port()
    return _client_connects(lab, f"tls/127.0.0.2:{port}", f"tls/{host}:{port}")


def test_host_option_adds_a_name_rustls_accepts(tmp_path: Path, lab: Path) -> None:
    """127.0.0.2 is loopback too, but not in the default certificate: a connector that
    dials it refuses the listener until ``--host ground=127.0.0.2`` is given."""
    assert not _listener_reachable(lab, "127.0.0.2")
    init_lab(tmp_path / "lab", hosts={"ground": ["127.0.0.2"]})
    assert _listener_reachable(tmp_path / "lab", "127.0.0.2")


def test_refuses_to_overwrite_without_force(tmp_path: Path) -> None:
    init_lab(tmp_path / "lab")
    before = {p: p.read_bytes() for p in (tmp_path / "lab").rglob("*") if p.is_file()}
    with pytest.raises(SecurityError, match=r"lab/ground: exists; refusing to overwrite"):
        init_lab(tmp_path / "lab")
    after = {p: p.read_bytes() for p in (tmp_path / "lab").rglob("*") if p.is_file()}
    assert after == before
    init_lab(tmp_path / "lab", force=True)
    for role in ROLES:
        f = RoleFiles.under(tmp_path / "lab", role)
        assert f.ca_cert.read_bytes() != before[f.ca_cert]
        assert f.key.read_bytes() != before[f.key]
    assert [p for p in (tmp_path / "lab").iterdir() if p.name.startswith(".")] == []


def test_one_role_directory_in_the_way_is_enough_to_refuse(tmp_path: Path) -> None:
    (tmp_path / "lab" / "vision").mkdir(parents=True)
    with pytest.raises(SecurityError, match="vision: exists"):
        init_lab(tmp_path / "lab")
    assert sorted(p.name for p in (tmp_path / "lab").iterdir()) == ["vision"]


@pytest.mark.parametrize(
    ("hosts", "days", "message"),
    [
        ({"gound": ["10.0.0.2"]}, 365, "--host gound=...: unknown role"),
        ({"ground": ["not a host"]}, 365, "'not a host' is neither an IP address nor a DNS name"),
        ({"ground": ["10.0.0.300"]}, 365, "neither an IP address nor a DNS name"),
        ({}, 0, "--days 0: expected 1..3650"),
    ],
)
def test_bad_options(tmp_path: Path, hosts: dict[str, list[str]], days: int, message: str) -> None:
    with pytest.raises(SecurityError, match=message.replace("(", r"\(").replace(".", r"\.")):
        init_lab(tmp_path / "lab", hosts=hosts, days=days)
    assert not (tmp_path / "lab").exists()


def test_written_zenoh_config_opens_from_its_directory(lab: Path) -> None:
    f = RoleFiles.under(lab, "ground")
    port = free_tcp_port()
    cwd = os.getcwd()
    os.chdir(f.directory)  # its paths are relative to it
    try:
        conf = zenoh.Config.from_file(str(f.zenoh_config))
        conf.insert_json5("listen/endpoints", f'["tls/127.0.0.1:{port}"]')
        assert _client_connects(lab, "", f"tls/127.0.0.1:{port}", listener_config=conf)
    finally:
        os.chdir(cwd)
    assert keys.for_every_vehicle(keys.mocap_pose()) in f.zenoh_config.read_text()


def _rhtl(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "rhtl.cli", "security", *args],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
    )


def test_cli(tmp_path: Path) -> None:
    lab = tmp_path / "lab"
    done = _rhtl("init", str(lab), "--host", "ground=10.0.0.2,gcs.lab", "--days", "30")
    assert done.returncode == 0, done.stderr
    assert f"{lab}/onboard/" in done.stdout and "CA's private key was not kept" in done.stdout
    san = _cert(RoleFiles.under(lab, "ground").cert).extensions.get_extension_for_class(
        x509.SubjectAlternativeName
    )
    assert "gcs.lab" in san.value.get_values_for_type(x509.DNSName)
    assert "10.0.0.2" in {str(ip) for ip in san.value.get_values_for_type(x509.IPAddress)}
    again = _rhtl("init", str(lab))
    assert again.returncode == 2 and "Traceback" not in again.stderr
    assert again.stderr.strip().splitlines() == [
        f"rhtl security: {lab}/ground: exists; refusing to overwrite a lab's security material "
        "(--force replaces it, and every machine then needs its new directory)"
    ]
    assert _rhtl("init", str(lab), "--force").returncode == 0
    bad = _rhtl("init", str(tmp_path / "other"), "--host", "ground")
    assert bad.returncode == 2
    assert bad.stderr.strip() == "rhtl security: --host 'ground': expected ROLE=HOST[,HOST...]"


def test_refuses_a_directory_others_may_change(tmp_path: Path) -> None:
    (tmp_path / "lab").mkdir()
    os.chmod(tmp_path / "lab", 0o777)
    with pytest.raises(SecurityError, match=r"permissions 0777 let other users change"):
        init_lab(tmp_path / "lab")
    assert list((tmp_path / "lab").iterdir()) == []
