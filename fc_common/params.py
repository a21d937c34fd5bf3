"""PARAM_VALUE / PARAM_SET value encoding, shared by the daemon and the sim.

MAVLink carries every parameter value in a float field. Two encodings exist for integer types
(MAVLink parameter protocol, "Parameter encoding"):

* **bytewise** (PX4; MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE): the integer's bytes are placed
  in the float's four bytes (an INT32 of 1 travels as the float whose bit pattern is 0x00000001, a
  denormal ~1.4e-45);
* **C cast** (ArduPilot; MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST): the integer is converted to
  the nearest float (exact up to 2^24).

REAL32 values are the float itself in both.
"""
from __future__ import annotations

import math
import struct

__all__ = ["INT_TYPES", "encode_param_value", "decode_param_value", "param_id_text"]

# MAV_PARAM_TYPE: 1 UINT8, 2 INT8, 3 UINT16, 4 INT16, 5 UINT32, 6 INT32, 7 UINT64, 8 INT64,
# 9 REAL32, 10 REAL64
INT_TYPES = {1: "<B", 2: "<b", 3: "<H", 4: "<h", 5: "<I", 6: "<i"}
MAV_PARAM_TYPE_REAL32 = 9
_F = struct.Struct("<f")


def encode_param_value(value: float, param_type: int, bytewise: bool) -> float:
    """The float to put in param_value for ``value`` of MAV_PARAM_TYPE ``param_type``."""
    fmt = INT_TYPES.get(param_type)
    if fmt is None:
        return float(value)
    iv = int(round(value))
    if not bytewise:
        return float(iv)
    raw = struct.pack(fmt, iv).ljust(4, b"\x00")
    return _F.unpack(raw)[0]


def decode_param_value(raw: float, param_type: int, bytewise: bool) -> float:
    """The parameter's value from the float carried in param_value (as float; exact for ints)."""
    fmt = INT_TYPES.get(param_type)
    if fmt is None:
        return float(raw)
    if not bytewise:
        return float(int(raw)) if math.isfinite(raw) else raw
    b = _F.pack(raw)
    size = struct.calcsize(fmt)
    return float(struct.unpack(fmt, b[:size])[0])


def param_id_text(param_id) -> str:
    """PARAM_VALUE.param_id as text (pymavlink gives str or bytes, NUL-padded to 16)."""
    s = param_id if isinstance(param_id, str) else bytes(param_id).decode(errors="replace")
    return s.split("\x00", 1)[0]
