"""MAVLink 2 message signing: the shared secret key and a codec that checks signatures safely.

A link opened with ``signing_key`` (32 raw bytes, or a file of 32 bytes or 64 hex chars)
signs everything it sends (link id 0) and checks what it receives; a frame that fails the
check (bad signature, replayed or stale timestamp) counts as ``LinkHealth.rejected``.

pymavlink 2.4.50's ``check_signature`` stores a packet's timestamp *before* it checks the
signature, so one forged packet with a future timestamp locks out the genuine stream.
:class:`SafeMAVLink` verifies the HMAC first and only then touches the timestamp table.
"""

from __future__ import annotations

import hashlib
import os
import time

from pymavlink.dialects.v20 import ardupilotmega as mav2

from ..link import LinkError

#: 2015-01-01 00:00 UTC: MAVLink signing timestamps count 10 us from here.
SIGNING_EPOCH_UNIX_S = 1420070400
#: A stream first seen with a timestamp this far behind ours is refused (10 us units: one minute).
NEW_STREAM_MAX_AGE = 6_000_000


def signing_now() -> int:
    """MAVLink signing timestamp for now (10 µs units since 2015-01-01)."""
    return int((time.time() - SIGNING_EPOCH_UNIX_S) * 1e5)


def load_signing_key(key: "bytes | str | os.PathLike") -> bytes:
    """A 32-byte secret key: given raw, or as a file holding 32 raw bytes or 64 hex chars."""
    if isinstance(key, (bytes, bytearray)):
        data = bytes(key)
    else:
        try:
            with open(key, "rb") as f:
                data = f.read()
        except OSError as exc:
            raise LinkError(f"cannot read signing key file {key!r}: {exc}") from None
        stripped = data.strip()
        if len(stripped) == 64:
            try:
                data = bytes.fromhex(stripped.decode("ascii"))
            except (ValueError, UnicodeDecodeError):
                pass
    if len(data) != 32:
        raise LinkError(f"signing key must be 32 bytes (or 64 hex chars), got {len(data)} bytes")
    return data


def enable_signing(key: bytes, receivers: list, senders: list) -> None:
    """Give every codec the key and the current timestamp; ``senders`` also sign what they pack."""
    for c in (*receivers, *senders):
        c.signing.secret_key = key
        c.signing.timestamp = signing_now()
    for c in senders:
        c.signing.sign_outgoing = True
        c.signing.link_id = 0


class SafeMAVLink(mav2.MAVLink):
    """pymavlink's codec with a signature check that verifies the HMAC *before* it
    updates the per-stream timestamp table (pymavlink 2.4.50 does it the other way round,
    so a forged future-timestamped packet would lock the genuine stream out)."""

    def check_signature(self, msgbuf, srcSystem, srcComponent):  # noqa: N803 (pymavlink API)
        key = self.signing.secret_key
        if key is None or len(msgbuf) < 13:
            return False
        digest = hashlib.sha256(key + bytes(msgbuf[:-6])).digest()[:6]
        if digest != bytes(msgbuf[-6:]):
            return False
        tlow, thigh = self.mav_sign_unpacker.unpack(msgbuf[-12:-6])
        timestamp = tlow + (thigh << 32)
        stream = (msgbuf[-13], srcSystem, srcComponent)
        last = self.signing.stream_timestamps.get(stream)
        if last is not None:
            if timestamp <= last:
                return False  # replay
        elif timestamp + NEW_STREAM_MAX_AGE < self.signing.timestamp:
            return False  # a new stream more than a minute in the past
        self.signing.stream_timestamps[stream] = timestamp
        self.signing.timestamp = max(self.signing.timestamp, timestamp)
        return True
