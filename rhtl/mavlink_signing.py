"""MAVLink 2 signature checking in the reference implementation's order.

pymavlink's generated ``MAVLink.check_signature`` records a stream's timestamp *before* it
compares the signature, so one forged packet with a far-future timestamp on the
autopilot's (link id, system, component) stream makes every genuine packet after it look
like a replay: a denial of service by anyone who can inject one datagram. The C library
(``mavlink_helpers.h`` ``mavlink_signature_check``, which PX4 and ArduPilot run) checks the
hash first and only then the timestamp, and updates state only for a packet that passed
both. :func:`use_reference_signature_check` installs that order on a pymavlink
``MAVLink`` object; both the flight interface and the SITL (which emulates the firmware)
use it.

Timestamp rules (MAVLink devguide, message signing): a known stream must move forward; a
new stream may be at most one minute (6,000,000 × 10 µs) older than our own timestamp; on
acceptance our timestamp becomes the maximum of the two.
"""

from __future__ import annotations

import hashlib
import struct
import types
from typing import Any

NEW_STREAM_MAX_AGE = 6_000_000  # 10 µs units: one minute


def check_signature_reference_order(
    mav: Any, msgbuf: bytearray, src_system: int, src_component: int
) -> bool:
    """``MAVLink.check_signature`` with the hash compared before any state changes."""
    signing = mav.signing
    if signing.secret_key is None:
        return False
    h = hashlib.sha256()
    h.update(signing.secret_key)
    h.update(msgbuf[:-6])
    if h.digest()[:6] != bytes(msgbuf[-6:]):
        return False
    link_id = msgbuf[-13]
    tlow, thigh = struct.unpack("<IH", bytes(msgbuf[-12:-6]))
    timestamp = tlow + (thigh << 32)
    key = (link_id, src_system, src_component)
    last = signing.stream_timestamps.get(key)
    if last is not None:
        if timestamp <= last:
            return False
    elif timestamp + NEW_STREAM_MAX_AGE < signing.timestamp:
        return False
    signing.stream_timestamps[key] = timestamp
    signing.timestamp = max(signing.timestamp, timestamp)
    return True


def use_reference_signature_check(mav: Any) -> None:
    """Make ``mav`` (a pymavlink ``MAVLink``) check signatures in the C library's order."""
    mav.check_signature = types.MethodType(check_signature_reference_order, mav)
