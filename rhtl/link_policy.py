"""Whether an autopilot link may fly without MAVLink 2 signing (issue 14).

Rule: a link that stays on this machine (``udpin``/``udpout``/``tcp`` on a loopback address:
the bundled SITL, a SITL in a container on ``127.0.0.1``) may be unsigned; every other link
(an address other hosts can reach, ``udpin://0.0.0.0`` which listens on every interface, a
serial telemetry radio) needs a signing key, or ``--insecure`` to fly unsigned anyway, and
then a warning is printed on every start. Without a key anyone who can reach the link can
command the vehicle: an unsigned force-disarm from another process dropped it from 1.2 m.

The MAVLink signing guide says the same of the autopilots' side: signing is what
authenticates a GCS; PX4 (``MAVLINK_SIGNING``/``MAV_x_...``) and ArduPilot (``SETUP_SIGNING``,
``GCS_MAVLINK::handle_setup_signing``) accept unsigned traffic until a key is installed.
"""

from __future__ import annotations

import ipaddress

from rhtl.links import LinkSpec, parse_link_url


def link_is_loopback(spec: LinkSpec) -> bool:
    """True when only processes on this machine can reach the link."""
    if spec.scheme == "serial":
        return False
    host = spec.host.strip("[]")
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:  # a host name other than localhost: another machine
        return False


class UnsignedLinkRefused(ValueError):
    """A non-loopback link without a key and without ``--insecure``."""


def unsigned_link_warning(url: str, signing_key: str | None, insecure: bool) -> str | None:
    """None when the link is signed or loopback; the warning to print when ``insecure``;
    raises :class:`UnsignedLinkRefused` otherwise (the caller exits 2)."""
    spec = parse_link_url(url)
    if signing_key or link_is_loopback(spec):
        return None
    what = (
        f"the autopilot link {spec} is not on this machine and MAVLink signing is off: "
        "anyone who can reach it can arm, disarm or steer the vehicle"
    )
    if not insecure:
        raise UnsignedLinkRefused(
            f"{what}; give --signing-key KEY (install it with `rhtl signing setup`) or "
            "--insecure to fly unsigned"
        )
    return f"warning: {what} (--insecure)"
