"""Fast MAVLink 2 codecs for the hot messages of a control loop (shared by the sim and the daemon).

pymavlink builds a message object and computes the X.25 CRC in a Python loop: ~7 µs to pack and
~10 µs to parse a message hot, four to six times that on a VM whose caches went cold during the
control period's sleep. These codecs use the message class's own pre-compiled ``struct`` and
``fastcrc`` (a pymavlink dependency) for CRC-16/MCRF4XX with CRC_EXTRA. Unsigned frames only: on a
signed link the callers use pymavlink. Byte-identical to pymavlink on encode, field-identical on
decode, and the decoder accepts nothing that ``fc_common.mav.DatagramParser`` refuses (tests in
tests/test_autopilot_wire.py and tests/test_fastmav.py).
"""
from __future__ import annotations

import operator
import struct

from fc_common.mav import mavlink2 as M  # noqa: F401  (sets MAVLINK20 before pymavlink)

__all__ = ["FastPacker", "FastPrefixPacker", "FastDecoder", "single_frame_msgid", "pack_message", "available"]

try:
    import fastcrc
    _crc = fastcrc.crc16.mcrf4xx
except Exception:  # noqa: BLE001 - pymavlink falls back to its pure-Python CRC
    _crc = None

available = _crc is not None


def single_frame_msgid(data: bytes) -> int | None:
    """The message id if ``data`` is exactly one unsigned MAVLink 2 frame (header checked, CRC not
    yet), else None."""
    if len(data) >= 12 and data[0] == 0xFD and data[2] == 0 and len(data) == data[1] + 12:
        return data[7] | (data[8] << 8) | (data[9] << 16)
    return None


class FastPacker:
    """Encode one message type without building a pymavlink message object: the payload by the
    message class's own pre-compiled ``struct`` (wire order), MAVLink 2 trailing-zero truncation,
    header, CRC-16/MCRF4XX with CRC_EXTRA (fastcrc, as pymavlink). Unsigned links only; the caller
    falls back to pymavlink for signed links. Byte-identical to ``msg.pack(mav)`` (tested)."""

    def __init__(self, msgcls):
        self.cls = msgcls
        self.msgid = msgcls.id
        self.st = msgcls.unpacker
        self.extra = bytes([msgcls.crc_extra])
        self.hdr = struct.Struct("<BBBBBBBHB")
        self.available = _crc is not None

    def pack(self, mav, *values) -> bytes:
        """``values`` in wire order (``ordered_fieldnames``, arrays flattened); bumps ``mav.seq``."""
        payload = self.st.pack(*values)
        plen = len(payload)
        while plen > 1 and payload[plen - 1] == 0:
            plen -= 1
        if plen != len(payload):
            payload = payload[:plen]
        seq = mav.seq
        mav.seq = (seq + 1) & 0xFF
        msgid = self.msgid
        hdr = self.hdr.pack(253, plen, 0, 0, seq, mav.srcSystem, mav.srcComponent, msgid & 0xFFFF, msgid >> 16)
        crc = _crc(self.extra, _crc(payload, _crc(hdr[1:], 0xFFFF)))
        return hdr + payload + struct.pack("<H", crc)

    def prefix(self, n_values: int, tail_values: tuple) -> "FastPrefixPacker":
        return FastPrefixPacker(self, n_values, tail_values)


class FastPrefixPacker:
    """A :class:`FastPacker` for messages whose trailing fields are constant (ODOMETRY's covariances
    and frame ids): the tail is packed once; only the leading ``n_values`` are packed per message."""

    def __init__(self, fp: FastPacker, n_values: int, tail_values: tuple):
        fmt = fp.st.format
        fmt = fmt if isinstance(fmt, str) else fmt.decode()
        full = fp.st.pack(*([0] * n_values), *tail_values)
        head = struct.Struct(fmt[:_format_prefix_len(fmt, n_values)])
        self.fp = fp
        self.head = head
        self.tail = full[head.size:]
        if self.tail.rstrip(b"\0") != self.tail:
            raise ValueError("the constant tail ends with zero bytes: use FastPacker.pack")
        self.plen = len(full)
        self.hdr = struct.Struct("<BBBBBBBHB")

    def pack(self, mav, *head_values) -> bytes:
        fp = self.fp
        seq = mav.seq
        mav.seq = (seq + 1) & 0xFF
        msgid = fp.msgid
        hdr = self.hdr.pack(253, self.plen, 0, 0, seq, mav.srcSystem, mav.srcComponent, msgid & 0xFFFF, msgid >> 16)
        h = self.head.pack(*head_values)
        crc = _crc(fp.extra, _crc(self.tail, _crc(h, _crc(hdr[1:], 0xFFFF))))
        return b"".join((hdr, h, self.tail, struct.pack("<H", crc)))


class _MessagePacker:
    """:class:`FastPacker` for a pymavlink message *object*: its fields read in wire order (arrays
    flattened, char arrays as one bytes value), packed without pymavlink's ``_pack`` (its header
    object, bytearray copies and CRC object). Does not bump ``mav.seq`` (as ``msg.pack``)."""

    __slots__ = ("fp", "getter", "flatten")

    def __init__(self, msgcls):
        self.fp = FastPacker(msgcls)
        types = dict(zip(msgcls.fieldnames, msgcls.fieldtypes))
        names = msgcls.ordered_fieldnames
        self.flatten = tuple(bool(n) and types.get(name) != "char" for name, n in zip(names, msgcls.array_lengths))
        self.getter = operator.attrgetter(*names) if len(names) > 1 else (lambda m, _n=names[0]: (getattr(m, _n),))

    def pack(self, mav, msg) -> bytes:
        vals = self.getter(msg)
        if True in self.flatten:
            flat = []
            for v, f in zip(vals, self.flatten):
                if f:
                    flat.extend(v)
                else:
                    flat.append(v)
            vals = flat
        seq = mav.seq
        frame = self.fp.pack(mav, *vals)
        mav.seq = seq
        return frame


_MSG_PACKERS: dict = {}


def pack_message(mav, msg) -> bytes:
    """``msg.pack(mav)`` byte for byte on an unsigned link (the caller checks ``available`` and that
    ``mav`` does not sign), ~3x cheaper; ``mav.seq`` untouched, as pymavlink's ``pack``. A message
    whose values the struct refuses (a char field given as ``str``) goes to pymavlink."""
    cls = type(msg)
    p = _MSG_PACKERS.get(cls)
    if p is None:
        p = _MSG_PACKERS[cls] = _MessagePacker(cls)
    try:
        return p.pack(mav, msg)
    except struct.error:
        return msg.pack(mav)


def _format_prefix_len(fmt: str, n_values: int) -> int:
    """Length of the struct format prefix that covers the first ``n_values`` values."""
    import re
    i = 1 if fmt[0] in "<>=!@" else 0
    count = 0
    for mobj in re.finditer(r"(\d*)([a-zA-Z?])", fmt[i:]):
        rep = int(mobj.group(1) or 1)
        if mobj.group(2) == "s":
            rep = 1
        if count + rep > n_values:
            raise ValueError("n_values splits a repeated field")
        count += rep
        if count == n_values:
            return i + mobj.end()
    raise ValueError("format has fewer values")


LAZY_ARRAY = 8          # arrays longer than this are unpacked only when read (ODOMETRY's covariances)


class _FastMsg:
    """The few attributes the handlers read, for a frame decoded by :class:`FastDecoder`. The
    fields are set at decode but for long arrays (ODOMETRY's two 21-value covariances), unpacked
    from the payload only when read (nobody reads them), then kept: equal to pymavlink's on access."""

    __slots__ = ("_id", "_type", "_src", "_comp", "_buf", "_p", "_arrays", "__dict__")

    def __getattr__(self, name: str):
        # only for attributes not set: the array fields, unpacked from the payload on first read
        if name[:1] == "_":                     # an unset slot (a copy, pickling): no recursion
            raise AttributeError(name)
        a = self._arrays.get(name)
        if a is None:
            raise AttributeError(name)
        v = self.__dict__[name] = list(a[0](self._p, a[1]))
        return v

    def get_msgId(self) -> int:  # noqa: N802 - pymavlink's spelling
        return self._id

    def get_type(self) -> str:
        return self._type

    def get_srcSystem(self) -> int:  # noqa: N802
        return self._src

    def get_srcComponent(self) -> int:  # noqa: N802
        return self._comp

    def get_msgbuf(self) -> bytes:
        return self._buf


def _field_layout(msgcls) -> list[tuple[str, str, int, int]] | None:
    """(name, struct code, count, byte offset) of each field in wire order, from the message's own
    struct format (one token per field: ``f``, ``4f``, ``50s``); None if the format does not map."""
    import re
    fmt = msgcls.unpacker.format
    fmt = fmt if isinstance(fmt, str) else fmt.decode()
    if fmt[:1] != "<":
        return None
    toks = re.findall(r"(\d*)([a-zA-Z?])", fmt[1:])
    names = msgcls.ordered_fieldnames
    if len(toks) != len(names):
        return None
    out, off = [], 0
    for name, (n, code), ln in zip(names, toks, msgcls.array_lengths):
        count = int(n or 1)
        if (ln or 1) != count and code != "s":
            return None
        out.append((name, code, count, off))
        off += struct.calcsize("<" + (n or "") + code)
    return out if off == msgcls.unpacker.size else None


class FastDecoder:
    """Decode one hot setpoint type from a datagram that is exactly one unsigned MAVLink 2 frame with
    a valid CRC; anything else returns None and goes through ``DatagramParser`` (so the refusal
    behaviour is the parser's by construction). Still one datagram at a time, nothing carried over.
    Field values equal pymavlink's decode (tested)."""

    def __init__(self, msgcls):
        self.cls = msgcls
        self.msgid = msgcls.id
        self.type = msgcls.msgname
        self.st = msgcls.unpacker
        self.size = msgcls.unpacker.size
        self.extra = bytes([msgcls.crc_extra])
        names, lens = msgcls.ordered_fieldnames, msgcls.array_lengths
        self.layout = []                       # (name, start index in the unpacked tuple, length or 0)
        i = 0
        for name, ln in zip(names, lens):
            self.layout.append((name, i, ln))
            i += ln if ln else 1
        # the fields unpacked at decode by one struct that skips the long arrays (pad bytes: ODOMETRY's
        # covariances), those unpacked when read (_FastMsg.__getattr__); short arrays (a quaternion,
        # the controls) are read by every handler and unpacked at once. A format that does not map:
        # everything at once, as pymavlink.
        fields = _field_layout(msgcls)
        self._eager = None
        self._arrays = {}
        if fields is not None and any(n > LAZY_ARRAY and c != "s" for _name, c, n, _off in fields):
            lazy = {name for name, c, n, _off in fields if n > LAZY_ARRAY and c != "s"}
            self._eager = struct.Struct("<" + "".join(
                f"{struct.calcsize('<' + c) * n}x" if name in lazy else (f"{n}{c}" if n > 1 else c)
                for name, c, n, _off in fields))
            self._eager_layout = []
            i = 0
            for name, c, n, _off in fields:
                if name in lazy:
                    continue
                k = n if (n > 1 and c != "s") else 0
                self._eager_layout.append((name, i, k))
                i += k or 1
            self._arrays = {name: (struct.Struct(f"<{n}{c}").unpack_from, off) for name, c, n, off in fields
                            if name in lazy}

    def decode(self, data: bytes):
        plen = data[1]
        if plen > self.size:
            return None
        end = 10 + plen
        crc = _crc(self.extra, _crc(memoryview(data)[1:end], 0xFFFF))
        if crc != data[end] | (data[end + 1] << 8):
            return None
        payload = data[10:end]
        if plen < self.size:
            payload = payload + bytes(self.size - plen)
        m = _FastMsg()
        m._id, m._type, m._src, m._comp, m._buf = self.msgid, self.type, data[5], data[6], data
        eager = self._eager
        d = m.__dict__
        if eager is not None:
            m._p, m._arrays = payload, self._arrays
            t = eager.unpack(payload)
            for name, i, n in self._eager_layout:
                d[name] = list(t[i:i + n]) if n else t[i]
            return m
        t = self.st.unpack(payload)
        for name, i, n in self.layout:
            d[name] = list(t[i:i + n]) if n else t[i]
        return m


