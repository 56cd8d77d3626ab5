"""A lab's certificate authority and the role certificates it signs (``cryptography``).

What zenoh 1.x's rustls/webpki needs, and what each certificate therefore carries:

* EC P-256 keys, SHA-256 signatures, X.509 v3, keys in unencrypted PKCS#8 PEM (zenoh reads
  the key file itself and takes no passphrase).
* Every rhtl process both listens and connects, so every role certificate is a server and a
  client certificate: extended key usage serverAuth **and** clientAuth (webpki refuses a
  client certificate without clientAuth and a server one without serverAuth), key usage
  digitalSignature, basicConstraints CA:FALSE.
* A connector checks the listener's name against the **subjectAltName** only (the CN is
  never used): every certificate names ``localhost``, ``127.0.0.1`` and ``::1``, plus the
  host names and addresses given for its role (``--host ground=10.0.0.2``).
* The common name is the role's (``rhtl-ground``): the access rules match it. It has no
  dot, so no public CA can issue a certificate with it — this matters because a zenoh
  *connector* trusts the public web roots besides our CA (a listener trusts only our CA).
* The CA: basicConstraints CA:TRUE with path length 0, key usage keyCertSign and cRLSign.
  Its private key is not kept (see :mod:`rhtl.security.lab_init`).
"""

from __future__ import annotations

import datetime
import ipaddress
import re
import secrets
from collections.abc import Sequence
from dataclasses import dataclass

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from rhtl.security.layout import common_name

LOOPBACK_NAMES: tuple[str, ...] = ("localhost", "127.0.0.1", "::1")
CLOCK_SKEW = datetime.timedelta(minutes=5)  # valid from a little before now
_DNS_RE = re.compile(
    r"^(?=.{1,253}$)([A-Za-z0-9]([A-Za-z0-9\-]{0,61}[A-Za-z0-9])?)(\.[A-Za-z0-9]([A-Za-z0-9\-]{0,61}[A-Za-z0-9])?)*\.?$"
)


@dataclass(frozen=True)
class Issued:
    """A certificate and its private key."""

    cert: x509.Certificate
    key: ec.EllipticCurvePrivateKey

    def cert_pem(self) -> bytes:
        return self.cert.public_bytes(serialization.Encoding.PEM)

    def key_pem(self) -> bytes:
        return self.key.private_bytes(
            serialization.Encoding.PEM,
            serialization.PrivateFormat.PKCS8,
            serialization.NoEncryption(),
        )


def subject_alt_name(host: str) -> x509.GeneralName:
    """``host`` as a SAN entry: an IP address, or a DNS name. Raises ValueError."""
    try:
        return x509.IPAddress(ipaddress.ip_address(host.strip("[]")))
    except ValueError:
        pass
    if not _DNS_RE.match(host) or host.replace(".", "").isdigit():
        raise ValueError(f"{host!r} is neither an IP address nor a DNS name")
    return x509.DNSName(host.rstrip("."))


def _key_usage(*, cert_sign: bool) -> x509.KeyUsage:
    return x509.KeyUsage(
        digital_signature=True,
        content_commitment=False,
        key_encipherment=False,
        data_encipherment=False,
        key_agreement=False,
        key_cert_sign=cert_sign,
        crl_sign=cert_sign,
        encipher_only=False,
        decipher_only=False,
    )


def make_ca(now: datetime.datetime, days: int) -> Issued:
    """A self-signed certificate authority valid for ``days`` from ``now``."""
    key = ec.generate_private_key(ec.SECP256R1())
    stamp = f"{now:%Y-%m-%d %H:%M} UTC {secrets.token_hex(4)}"  # tells two labs apart
    name = x509.Name(
        [
            x509.NameAttribute(NameOID.ORGANIZATION_NAME, "rhtl lab"),
            x509.NameAttribute(NameOID.COMMON_NAME, f"rhtl lab CA {stamp}"),
        ]
    )
    cert = (
        x509.CertificateBuilder()
        .subject_name(name)
        .issuer_name(name)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - CLOCK_SKEW)
        .not_valid_after(now + datetime.timedelta(days=days))
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(_key_usage(cert_sign=True), critical=True)
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
        .sign(key, hashes.SHA256())
    )
    return Issued(cert, key)


def make_role_certificate(
    ca: Issued,
    role: str,
    hosts: Sequence[str],
    now: datetime.datetime,
    days: int,
) -> Issued:
    """``role``'s certificate, signed by ``ca``, valid for ``days`` from ``now`` (never past
    the CA), for the loopback names and ``hosts``."""
    key = ec.generate_private_key(ec.SECP256R1())
    names = list(dict.fromkeys(subject_alt_name(h) for h in (*LOOPBACK_NAMES, *hosts)))
    not_after = min(now + datetime.timedelta(days=days), ca.cert.not_valid_after_utc)
    cert = (
        x509.CertificateBuilder()
        .subject_name(
            x509.Name(
                [
                    x509.NameAttribute(NameOID.ORGANIZATION_NAME, "rhtl lab"),
                    x509.NameAttribute(NameOID.COMMON_NAME, common_name(role)),
                ]
            )
        )
        .issuer_name(ca.cert.subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - CLOCK_SKEW)
        .not_valid_after(not_after)
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(_key_usage(cert_sign=False), critical=True)
        .add_extension(
            x509.ExtendedKeyUsage(
                [ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]
            ),
            critical=False,
        )
        .add_extension(x509.SubjectAlternativeName(names), critical=False)
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
        .add_extension(
            x509.AuthorityKeyIdentifier.from_issuer_public_key(ca.key.public_key()), critical=False
        )
        .sign(ca.key, hashes.SHA256())
    )
    return Issued(cert, key)
