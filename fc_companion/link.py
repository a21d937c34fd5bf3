"""MAVLink link to the autopilot: transports, framing, signing, encoding (the daemon's I/O edge).

Transports (``LinkConfig.connect``, pymavlink-style URLs):
* ``udpin:HOST:PORT``  bind and listen; replies go to the address the autopilot's heartbeat came
  from (not to whoever wrote last, so a stray datagram cannot redirect our setpoints);
* ``udpout:HOST:PORT`` send first to HOST:PORT from an ephemeral port;
* ``tcp:HOST:PORT``, ``tcpin:HOST:PORT``, or a serial device ``/dev/ttyX[,BAUD]`` through pymavlink's
  own connection classes (byte streams: there the parser necessarily keeps state across reads).

UDP datagrams are parsed one by one with a reset parser (``fc_common.mav.DatagramParser``); one
longer than ``MAX_DATAGRAM_BYTES`` is refused unparsed (counted ``oversized``). Every
frame sent or received can be written to a tlog (8-byte big-endian µs timestamp + frame, the format
pymavlink and MAVProxy read).

Arrival times: a UDP datagram carries the kernel's receive timestamp (SO_TIMESTAMPNS, taken when
the datagram reached the socket, not when the loop got round to reading it), converted to the
monotonic clock; the state's age at send and the stale-state detection use it. Stream transports
(TCP, serial) are stamped when read.
"""
from __future__ import annotations

import logging
import select
import socket
import struct
import time
from collections import Counter
from typing import Callable

from fc_common import fastmav
from fc_common.mav import DatagramParser, load_signing_key, mavlink2, new_mav, setup_signing

log = logging.getLogger(__name__)

_TLOG_STAMP = struct.Struct(">Q")
_TIMESPEC = struct.Struct("@qq")
_U32 = struct.Struct("@I")
# Linux SO_TIMESTAMPNS (== SCM_TIMESTAMPNS); Python's socket module does not export it
SO_TIMESTAMPNS = 35


def _realtime_minus_monotonic() -> float:
    """The realtime clock − the monotonic one, from the tightest of three monotonic brackets around
    a realtime read: a process preempted between two reads (milliseconds on a loaded machine) would
    otherwise shift every kernel stamp converted with it by that much."""
    best_width, best = None, 0.0
    for _ in range(3):
        m1 = time.monotonic()
        t = time.time()
        m2 = time.monotonic()
        if best_width is None or m2 - m1 < best_width:
            best_width, best = m2 - m1, t - 0.5 * (m1 + m2)
            if best_width < 5e-6:
                break
    return best
# Linux SO_RXQ_OVFL: each datagram carries the socket's count of datagrams the kernel dropped because
# the receive buffer was full (the daemon did not read in time); not exported by Python either
SO_RXQ_OVFL = 40
# receive buffer asked for (the kernel caps it at net.core.rmem_max): a SITL's onboard link at a 5x
# speed-up fills 1 MiB in well under a second of a stalled reader, and what overflows is the newest
# datagrams, heartbeats among them
RCVBUF_BYTES = 8 << 20
# Longest datagram parsed: a MAVLink 2 frame is at most 280 bytes and autopilots send one frame (or a
# few) per datagram. Parsing costs ~0.23 ms per KB of junk here (a 64 KB datagram ~15 ms, more than
# a 10 ms tick), so anything longer is refused unparsed and counted as ``oversized``.
MAX_DATAGRAM_BYTES = 4096


class LinkError(RuntimeError):
    pass


def _host_port(rest: str) -> tuple[str, int]:
    host, _, port = rest.rpartition(":")
    if not host or not port.isdigit():
        raise LinkError(f"expected HOST:PORT, got {rest!r}")
    return host, int(port)


class UdpTransport:
    """udpin / udpout on a plain non-blocking socket."""

    is_datagram = True

    def __init__(self, url: str):
        kind, _, rest = url.partition(":")
        host, port = _host_port(rest)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF_BYTES)
        if kind == "udpin":
            self.sock.bind((host, port))
            self.peer: tuple[str, int] | None = None
            self.fixed_peer = False
        else:
            self.sock.bind(("127.0.0.1" if host.startswith("127.") else "0.0.0.0", 0))
            self.peer = (host, port)
            self.fixed_peer = True
        self.sock.setblocking(False)
        self.local_address = self.sock.getsockname()
        try:
            self.sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
            self.kernel_stamps = True
        except OSError:                          # not Linux: stamped when read
            self.kernel_stamps = False
        try:
            self.sock.setsockopt(socket.SOL_SOCKET, SO_RXQ_OVFL, 1)
        except OSError:                          # not Linux: drops not reported
            pass
        # datagrams the kernel dropped on a full receive buffer (SO_RXQ_OVFL), since the socket opened
        self.kernel_drops = 0
        self.baud = None
        self.handed_at: float | None = None

    def fileno(self) -> int:
        return self.sock.fileno()

    def recv_all(self) -> list[tuple[bytes, object, float | None]]:
        """Every datagram waiting, as (data, source address, arrival time on the monotonic clock
        from the kernel's receive stamp, or None where the platform gives none)."""
        out = []
        if not self.kernel_stamps:
            recv = self.sock.recvfrom
            while True:
                try:
                    data, addr = recv(65535)
                except (BlockingIOError, InterruptedError):
                    return out
                except ConnectionRefusedError:      # ICMP port unreachable from an earlier send
                    continue
                out.append((data, addr, None))
        recvmsg = self.sock.recvmsg
        offset = None
        while True:
            try:
                data, anc, _flags, addr = recvmsg(65535, 96)
            except (BlockingIOError, InterruptedError):
                return out
            except ConnectionRefusedError:
                continue
            t_rx = None
            for level, kind, payload in anc:
                if level != socket.SOL_SOCKET:
                    continue
                if kind == SO_TIMESTAMPNS and len(payload) >= 16:
                    if offset is None:           # realtime − monotonic, once per drain
                        offset = _realtime_minus_monotonic()
                    sec, nsec = _TIMESPEC.unpack_from(payload)
                    t_rx = sec + nsec * 1e-9 - offset
                elif kind == SO_RXQ_OVFL and len(payload) >= 4:
                    self.kernel_drops = _U32.unpack_from(payload)[0]
            out.append((data, addr, t_rx))

    def set_peer(self, addr) -> None:
        if not self.fixed_peer and addr != self.peer:
            log.info("autopilot address %s:%d", *addr)
            self.peer = addr

    def send(self, data: bytes) -> bool:
        if self.peer is None:
            return False
        try:
            # the moment the datagram is handed to the kernel: on loopback the receiver has it when
            # sendto returns, but sendto may return late (the woken receiver can preempt us)
            self.handed_at = time.monotonic()
            self.sock.sendto(data, self.peer)
            return True
        except (BlockingIOError, ConnectionRefusedError, OSError):
            return False

    def close(self) -> None:
        self.sock.close()


class StreamTransport:
    """TCP or serial through pymavlink's connection classes (used for their transport only)."""

    is_datagram = False

    def __init__(self, url: str):
        from pymavlink import mavutil
        try:
            self.conn = mavutil.mavlink_connection(url, dialect="common", autoreconnect=True)
        except Exception as exc:  # noqa: BLE001 - pyserial / socket errors of many kinds
            raise LinkError(f"cannot open {url!r}: {exc}") from exc
        self.local_address = url
        dev, _, baud = url.partition(",")
        self.baud = int(baud) if baud.isdigit() else (57600 if dev.startswith(("/dev/", "COM")) else None)

    def fileno(self) -> int:
        fd = getattr(self.conn, "fd", None)
        return -1 if fd is None else fd

    def recv_all(self) -> list[tuple[bytes, object, float | None]]:
        out = []
        for _ in range(64):
            data = self.conn.recv(4096)
            if not data:
                break
            out.append((bytes(data), None, None))
        return out

    def set_peer(self, addr) -> None:
        pass

    def send(self, data: bytes) -> bool:
        try:
            self.conn.write(data)
            return True
        except OSError:
            return False

    def close(self) -> None:
        self.conn.close()


def open_transport(url: str):
    kind = url.partition(":")[0]
    if kind in ("udpin", "udpout", "udp"):
        return UdpTransport(url if kind != "udp" else "udpin" + url[3:])
    return StreamTransport(url)


class MavLink:
    """Framing, signing and counters over a transport. ``receive()`` returns every good message
    with its arrival time; ``send(msg)`` packs (signs) and sends one."""

    def __init__(self, url: str, source_system: int, source_component: int, signing_key_file: str = "",
                 clock: Callable[[], float] = time.monotonic, transport=None):
        self.transport = transport if transport is not None else open_transport(url)
        self.mav = new_mav(source_system, source_component)
        self.parser = DatagramParser(self.mav)
        self.clock = clock
        self.signed = bool(signing_key_file)
        if signing_key_file:
            setup_signing(self.mav, load_signing_key(signing_key_file))
        self.sent = Counter()
        self.received = Counter()
        self.send_failures = 0
        self._drops_logged = 0               # the transport's drop count when last logged
        self._drops_logged_t = -1e18
        self.tlog = None
        # hot path (unsigned datagram links): the state messages in, the setpoints out, without
        # pymavlink's message objects and Python CRC (fc_common.fastmav; byte-identical)
        self.fast = fastmav.available and not self.signed and self.transport.is_datagram
        self._fast_rx = {c.id: fastmav.FastDecoder(c) for c in (
            mavlink2.MAVLink_odometry_message, mavlink2.MAVLink_attitude_quaternion_message,
            mavlink2.MAVLink_local_position_ned_message)} if self.fast else {}
        self.accept_ids: frozenset[int] | None = None   # None: parse everything
        self.skipped = 0
        self.watch_source: tuple[int, int] | None = None      # (sysid, compid) whose skips are counted
        self.skipped_from_source: dict[int, int] = {}         # message id -> frames skipped
        self._fp_att = fastmav.FastPacker(mavlink2.MAVLink_set_attitude_target_message)
        self._fp_act = fastmav.FastPacker(mavlink2.MAVLink_set_actuator_control_target_message)

    # ------------------------------------------------------------------ records
    def accept_only(self, msg_ids) -> None:
        """Parse only these message ids (single-frame unsigned datagrams of others are skipped
        unparsed, counted in ``skipped`` and still written to the tlog)."""
        self.accept_ids = frozenset(msg_ids)

    def open_tlog(self, path) -> None:
        self.tlog = open(path, "wb", buffering=1 << 16)
        self._tlog_pending: list[tuple[float, bytes]] = []

    def _tlog(self, frame: bytes) -> None:
        # stamped now, formatted and written at the next flush (after the tick's setpoint left: the
        # file is the same, the kernel has it at the same moments), or every 256 frames
        p = self._tlog_pending
        p.append((time.time(), frame))
        if len(p) >= 256:
            self._tlog_write()

    def _tlog_write(self) -> None:
        p = self._tlog_pending
        if p:
            pack, write = _TLOG_STAMP.pack, self.tlog.write
            for t, frame in p:
                write(pack(int(t * 1e6)) + frame)
            p.clear()

    def flush(self) -> None:
        if self.tlog is not None:
            self._tlog_write()
            self.tlog.flush()

    def close(self) -> None:
        if self.tlog is not None:
            self._tlog_write()
            self.tlog.close()
            self.tlog = None
        self.transport.close()

    # ------------------------------------------------------------------ I/O
    def fileno(self) -> int:
        return self.transport.fileno()

    def wait(self, timeout_s: float) -> bool:
        """Block until data is readable or the timeout passes; True if readable."""
        fd = self.transport.fileno()
        if fd < 0:
            time.sleep(max(0.0, timeout_s))
            return False
        r, _, _ = select.select([fd], [], [], max(0.0, timeout_s))
        return bool(r)

    def receive(self) -> list[tuple[object, float, object]]:
        """Every good message waiting, as (message, arrival time, source address)."""
        out = []
        clock = self.clock
        fast_rx = self._fast_rx
        kernel_ok = clock is time.monotonic      # kernel stamps are on the real monotonic clock
        t_read = clock()
        for data, addr, t_rx in self.transport.recv_all():
            # a kernel stamp is never later than the read; one absurdly early (the wall clock was
            # stepped between the stamp and the read) is not trusted
            t = t_rx if (t_rx is not None and kernel_ok and t_read - 10.0 < t_rx <= t_read + 1e-3) else clock()
            if len(data) > MAX_DATAGRAM_BYTES and self.transport.is_datagram:
                self.parser.datagrams += 1
                self.parser.errors["oversized"] += 1
                continue
            if fast_rx:
                msgid = fastmav.single_frame_msgid(data)
                if self.accept_ids is not None and msgid is not None and msgid not in self.accept_ids:
                    # a message nobody here reads (PX4's onboard link streams ~30 kinds): not parsed
                    self.skipped += 1
                    if self.watch_source is not None and (data[5], data[6]) == self.watch_source:
                        n = self.skipped_from_source.get(msgid)
                        if n is not None or len(self.skipped_from_source) < 512:
                            self.skipped_from_source[msgid] = (n or 0) + 1
                    cls = mavlink2.mavlink_map.get(msgid)
                    self.received[cls.msgname if cls is not None else f"UNKNOWN_{msgid}"] += 1
                    if self.tlog is not None:
                        self._tlog(data)
                    continue
                dec = fast_rx.get(msgid)
                m = dec.decode(data) if dec is not None else None
                if m is not None:          # anything the fast path declines goes to the parser
                    self.parser.datagrams += 1
                    self.parser.frames += 1
                    self.received[m.get_type()] += 1
                    if self.tlog is not None:
                        self._tlog(data)
                    out.append((m, t, addr))
                    continue
            if self.transport.is_datagram:
                msgs = self.parser.parse(data)
            else:
                msgs = self._parse_stream(data)
            for m in msgs:
                self.received[m.get_type()] += 1
                if self.tlog is not None:
                    self._tlog(bytes(m.get_msgbuf()))
                out.append((m, t, addr))
        drops = self.kernel_drops
        if drops > self._drops_logged and t_read - self._drops_logged_t >= 5.0:
            log.warning("the kernel dropped %d datagrams from the autopilot (%d in all): the receive buffer "
                        "was full, this process did not read for a while", drops - self._drops_logged, drops)
            self._drops_logged, self._drops_logged_t = drops, t_read
        return out

    @property
    def kernel_drops(self) -> int:
        """Datagrams the kernel dropped on a full receive buffer (UDP on Linux; 0 elsewhere)."""
        return getattr(self.transport, "kernel_drops", 0)

    def _parse_stream(self, data: bytes) -> list:
        out = []
        try:
            msgs = self.mav.parse_buffer(data) or []
        except Exception as exc:  # noqa: BLE001
            self.parser.errors["stream_error"] += 1
            log.debug("stream parse error: %s", exc)
            return out
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                self.parser.errors["bad_data"] += 1
            elif m.get_msgId() < 0:
                self.parser.errors["unknown_msgid"] += 1
            else:
                out.append(m)
        return out

    def send(self, msg) -> bool:
        return self._send_frame(msg.pack(self.mav), msg.get_type())

    def _send_frame(self, frame: bytes, type_name: str) -> bool:
        ok = self.transport.send(frame)
        if ok:
            self.sent[type_name] += 1
            if self.tlog is not None:
                self._tlog(frame)
        else:
            self.send_failures += 1
        return ok

    def send_attitude_target(self, time_boot_ms: int, target_system: int, target_component: int, type_mask: int,
                             q, roll_rate: float, pitch_rate: float, yaw_rate: float, thrust: float) -> bool:
        """SET_ATTITUDE_TARGET (q NED→FRD, body rates FRD, thrust 0..1)."""
        if self.fast:
            frame = self._fp_att.pack(self.mav, time_boot_ms & 0xFFFFFFFF, q[0], q[1], q[2], q[3], roll_rate,
                                      pitch_rate, yaw_rate, thrust, target_system, target_component, type_mask)
            return self._send_frame(frame, "SET_ATTITUDE_TARGET")
        return self.send(self.mav.set_attitude_target_encode(time_boot_ms & 0xFFFFFFFF, target_system, target_component,
                                                             type_mask, list(q), roll_rate, pitch_rate, yaw_rate,
                                                             thrust))

    def send_actuator_controls(self, time_usec: int, target_system: int, target_component: int, controls) -> bool:
        """SET_ACTUATOR_CONTROL_TARGET group 0 (roll, pitch, yaw torque −1..1, thrust 0..1, 4 unused)."""
        if self.fast:
            frame = self._fp_act.pack(self.mav, time_usec, *controls, 0, target_system, target_component)
            return self._send_frame(frame, "SET_ACTUATOR_CONTROL_TARGET")
        return self.send(self.mav.set_actuator_control_target_encode(time_usec, 0, target_system, target_component,
                                                                     list(controls)))

    @property
    def refused(self) -> Counter:
        return self.parser.errors


M = mavlink2
