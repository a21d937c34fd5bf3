"""MAVLink 2 helpers shared by the daemon and the sim (each talks to the other only through MAVLink).

* ``MAVLINK20=1`` is set here, before pymavlink is imported; the common dialect is used.
* :class:`DatagramParser` parses **each datagram on its own**: pymavlink keeps a partial frame
  across calls, so one hostile datagram announcing a long frame would swallow the next valid ones
  (AUTOPILOT_NOTES). Every refusal is counted by reason.
* MAVLink 2 signing: :func:`load_signing_key` reads a 32-byte key from a file (never from YAML, never
  logged); :func:`setup_signing` keys a ``MAVLink`` object, signing outgoing frames and refusing
  unsigned or badly signed incoming ones.
"""
from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"

import time  # noqa: E402
from collections import Counter  # noqa: E402
from pathlib import Path  # noqa: E402

from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

__all__ = ["mavlink2", "DatagramParser", "new_mav", "load_signing_key", "setup_signing", "SigningKeyError"]

_HEADER_START = mavlink2.HEADER_LEN_V1 + 2
_SIGNING_EPOCH_S = 1420070400.0          # 2015-01-01T00:00:00Z


def new_mav(src_system: int, src_component: int) -> "mavlink2.MAVLink":
    """A MAVLink 2 encoder/decoder object (no file: callers send the packed bytes themselves)."""
    mav = mavlink2.MAVLink(None, srcSystem=src_system, srcComponent=src_component)
    mav.robust_parsing = True
    return mav


class DatagramParser:
    """Parse one datagram at a time with a given ``MAVLink`` object; count what was refused.

    Counters (``errors``): ``bad_crc``, ``bad_signature``, ``bad_prefix``, ``bad_length``,
    ``truncated``, ``unknown_msgid``, ``other``; ``frames`` counts the good frames."""

    def __init__(self, mav: "mavlink2.MAVLink"):
        self.mav = mav
        mav.robust_parsing = True
        self.errors: Counter[str] = Counter()
        self.frames = 0
        self.datagrams = 0

    def parse(self, data: bytes) -> list:
        mav = self.mav
        # reset the parser: nothing of an earlier datagram may survive into this one
        mav.buf = bytearray()
        mav.buf_index = 0
        mav.expected_length = _HEADER_START
        mav.have_prefix_error = False
        self.datagrams += 1
        out = []
        chunk = data
        while True:
            try:
                m = mav.parse_char(chunk)
            except Exception as exc:  # noqa: BLE001 - pymavlink raises several types on garbage
                self.errors[_classify(str(exc))] += 1
                m = None
                if mav.buf_len() == 0:
                    break
                chunk = b""
                continue
            chunk = b""
            if m is None:
                break
            tp = m.get_type()
            if tp == "BAD_DATA":
                self.errors[_classify(getattr(m, "reason", ""))] += 1
                continue
            if tp == "UNKNOWN" or m.get_msgId() < 0:
                self.errors["unknown_msgid"] += 1
                continue
            self.frames += 1
            out.append(m)
        if mav.buf_len() > 0:
            self.errors["truncated"] += 1
            mav.buf = bytearray()
            mav.buf_index = 0
            mav.expected_length = _HEADER_START
        return out

    @property
    def refused(self) -> int:
        return sum(self.errors.values())


def _classify(reason: str) -> str:
    r = reason.lower()
    if "signature" in r:
        return "bad_signature"
    if "crc" in r:
        return "bad_crc"
    if "prefix" in r:
        return "bad_prefix"
    if "length" in r or "unpack" in r or "incompat" in r:
        return "bad_length"
    return "other"


class SigningKeyError(ValueError):
    pass


def load_signing_key(path: str | Path) -> bytes:
    """A 32-byte MAVLink 2 signing key from ``path``: 32 raw bytes, or 64 hex digits (whitespace
    ignored). The key itself never appears in an error or a log."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise SigningKeyError(f"{p}: cannot read signing key: {exc.strerror or exc}") from exc
    if len(raw) == 32:
        return raw
    text = raw.decode("ascii", errors="replace").strip()
    if len(text) == 64:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass
    raise SigningKeyError(f"{p}: a signing key must be 32 raw bytes or 64 hex digits ({len(raw)} bytes found)")


def signing_timestamp_now() -> int:
    """MAVLink signing timestamp: 10 µs units since 2015-01-01."""
    return int((time.time() - _SIGNING_EPOCH_S) * 100_000)


def setup_signing(mav: "mavlink2.MAVLink", key: bytes, link_id: int = 0,
                  allow_unsigned: frozenset[str] = frozenset()) -> None:
    """Sign outgoing frames; refuse unsigned incoming frames except the message types named in
    ``allow_unsigned`` (empty by default: everything must be signed)."""
    if len(key) != 32:
        raise SigningKeyError("signing key must be 32 bytes")
    mav.signing.secret_key = key
    mav.signing.sign_outgoing = True
    mav.signing.link_id = link_id
    mav.signing.timestamp = signing_timestamp_now()
    allowed_ids = {getattr(mavlink2, f"MAVLINK_MSG_ID_{n}") for n in allow_unsigned}
    mav.signing.allow_unsigned_callback = lambda _mav, msg_id: msg_id in allowed_ids
