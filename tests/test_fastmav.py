"""The daemon's fast codecs: byte-identical to pymavlink on encode, equal on decode, and no laxer
than DatagramParser on corrupted frames."""
import math
import random

from fc_common.fastmav import FastDecoder, single_frame_msgid
from fc_common.mav import DatagramParser, mavlink2 as M, new_mav
from fc_companion.link import MavLink

from fc_testbed.fake_autopilot import FakeAutopilot, FakeTransport


def _rf(rng):
    return rng.choice([0.0, -0.0, 1.0, rng.uniform(-1e3, 1e3), rng.uniform(-1e-6, 1e-6), math.nan])


def _same(a, b):
    if isinstance(a, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, float) and math.isnan(a):
        return isinstance(b, float) and math.isnan(b)
    return a == b


def test_setpoint_packers_byte_identical():
    rng = random.Random(1)
    ap = FakeAutopilot()
    link = MavLink("udpin:fake", 1, 191, transport=FakeTransport(ap))
    assert link.fast
    ref = new_mav(1, 191)
    for _ in range(300):
        ref.seq = link.mav.seq
        t = rng.randrange(1 << 32)
        q = [_rf(rng) for _ in range(4)]
        r = [_rf(rng) for _ in range(4)]
        mask = rng.randrange(256)
        fast = link._fp_att.pack(link.mav, t, *q, *r, 1, 1, mask)
        assert fast == ref.set_attitude_target_encode(t, 1, 1, mask, q, *r).pack(ref)
        ref.seq = link.mav.seq
        tu = rng.randrange(1 << 62)
        c = [_rf(rng) for _ in range(8)]
        fast = link._fp_act.pack(link.mav, tu, *c, 0, 1, 1)
        assert fast == ref.set_actuator_control_target_encode(tu, 0, 1, 1, c).pack(ref)


def test_state_decoders_equal_pymavlink_and_refuse_no_less():
    rng = random.Random(2)
    tx = new_mav(1, 1)
    parser = DatagramParser(new_mav(1, 191))
    decs = {c.id: FastDecoder(c) for c in (M.MAVLink_odometry_message, M.MAVLink_attitude_quaternion_message,
                                           M.MAVLink_local_position_ned_message)}
    for i in range(300):
        k = i % 3
        if k == 0:
            msg = M.MAVLink_odometry_message(rng.randrange(1 << 50), 1, 8, *[_rf(rng) for _ in range(3)],
                                             [_rf(rng) for _ in range(4)], *[_rf(rng) for _ in range(6)],
                                             [_rf(rng) for _ in range(21)], [_rf(rng) for _ in range(21)], 0, 1, 100)
        elif k == 1:
            msg = M.MAVLink_attitude_quaternion_message(rng.randrange(1 << 32), *[_rf(rng) for _ in range(7)],
                                                        [0.0] * 4)
        else:
            msg = M.MAVLink_local_position_ned_message(rng.randrange(1 << 32), *[_rf(rng) for _ in range(6)])
        data = msg.pack(tx)
        mid = single_frame_msgid(data)
        assert mid == msg.id
        fast = decs[mid].decode(data)
        ref = parser.parse(data)[0]
        assert all(_same(getattr(fast, n), getattr(ref, n)) for n in msg.fieldnames)
        for _ in range(5):
            bad = bytearray(data)
            bad[rng.randrange(1, len(bad))] ^= 1 << rng.randrange(8)
            bad = bytes(bad)
            if single_frame_msgid(bad) != msg.id:
                continue
            f = decs[msg.id].decode(bad)
            if f is not None:
                r = parser.parse(bad)
                assert len(r) == 1 and all(_same(getattr(f, n), getattr(r[0], n)) for n in msg.fieldnames)


def test_signed_links_never_take_the_fast_path(tmp_path):
    kf = tmp_path / "k"
    kf.write_bytes(bytes(range(32)))
    link = MavLink("udpin:fake", 1, 191, str(kf), transport=FakeTransport(FakeAutopilot()))
    assert not link.fast and not link._fast_rx


_INT_RANGES = {"uint8_t": (0, 255), "int8_t": (-128, 127), "uint16_t": (0, 65535), "int16_t": (-32768, 32767),
               "uint32_t": (0, 2**32 - 1), "int32_t": (-2**31, 2**31 - 1), "uint64_t": (0, 2**64 - 1),
               "int64_t": (-2**63, 2**63 - 1), "uint8_t_mavlink_version": (0, 255)}


def _value(rng, ftype: str, n: int):
    if ftype == "char":
        return bytes(rng.randrange(32, 127) for _ in range(rng.randrange(0, (n or 1) + 1)))
    one = (lambda: _rf(rng)) if ftype in ("float", "double") else (lambda: rng.choice(
        [0, rng.randint(*_INT_RANGES[ftype])]))
    return [one() for _ in range(n)] if n else one()


def test_pack_message_byte_identical_for_every_message():
    """fastmav.pack_message (the sim's Links.pack on unsigned links) against pymavlink's pack, every
    message of the common dialect, random values (zeros among them: MAVLink 2 truncation)."""
    from fc_common.fastmav import pack_message
    rng = random.Random(3)
    for cls in M.mavlink_map.values():
        types = dict(zip(cls.fieldnames, cls.fieldtypes))
        lens = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
        for seq in (0, 255, rng.randrange(256)):
            args = [_value(rng, types[n], lens[n]) for n in cls.fieldnames]
            msg = cls(*args)
            a, b = new_mav(7, 42), new_mav(7, 42)
            a.seq = b.seq = seq
            assert pack_message(a, msg) == cls(*args).pack(b), cls.msgname
            assert a.seq == seq
