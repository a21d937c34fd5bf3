"""The sim's UDP links (PX4 ``mavlink_main``: one MAVLink instance per link): the sockets, MAVLink 2
signing, the peers each link sends to, the sending of frames (every frame also into the tlog), the
wait for datagrams with a wake-up for ``stop()``, and STATUSTEXT on every link."""
from __future__ import annotations

import logging
import select
import socket
import time
from collections import Counter
from dataclasses import dataclass, field

from fc_common.fastmav import available as _fast_available
from fc_common.fastmav import pack_message as _fast_pack
from fc_common.mav import DatagramParser, mavlink2, new_mav, setup_signing
from fc_sim.config import LinkConfig, SimConfig

__all__ = ["Link", "Stream", "Links", "open_link"]

_log = logging.getLogger(__name__)

M = mavlink2


@dataclass
class Stream:
    msgid: int
    interval_us: int          # 0: off
    next_us: int = 0
    asked_us: int = 0         # the interval a client asked for (MESSAGE_INTERVAL's; 0: none, the default)


# the fastest stream a link takes when its configuration names none: the API link as PX4's onboard
# instance, whose mavlink loop is hard-limited to 1000 Hz (mavlink_main.cpp, MAVLINK_MIN_INTERVAL)
API_MAX_RATE_HZ = 1000.0
GCS_MAX_RATE_HZ = 50.0


@dataclass
class Link:
    cfg: LinkConfig
    index: int
    sock: socket.socket
    mav: object
    parser: DatagramParser
    peers: list = field(default_factory=list)
    streams: dict = field(default_factory=dict)     # msgid → Stream (fc_sim.mavlink.streams)
    defaults: dict = field(default_factory=dict)    # msgid → default interval, µs
    next_due_us: int = 0
    active: list = field(default_factory=list)
    max_rate_hz: float = API_MAX_RATE_HZ
    signed: bool = False

    @property
    def role(self) -> str:
        return self.cfg.role

    @property
    def local(self) -> tuple[str, int]:
        return self.sock.getsockname()[:2]


def open_link(index: int, lc: LinkConfig, cfg: SimConfig, signing_key: bytes | None) -> Link:
    """The bound, non-blocking socket of one link, its MAVLink state (signed with ``signing_key``
    when given) and its configured peer (udpout; udpin links wait for a peer to write)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    s.bind((lc.bind_host, lc.bind_port))
    s.setblocking(False)
    mav = new_mav(cfg.system_id, cfg.component_id)
    signed = False
    if signing_key is not None:
        setup_signing(mav, signing_key, link_id=index, allow_unsigned=frozenset(cfg.signing.allow_unsigned))
        signed = True
    max_rate = lc.max_rate_hz or (API_MAX_RATE_HZ if lc.role == "api" else GCS_MAX_RATE_HZ)
    ln = Link(cfg=lc, index=index, sock=s, mav=mav, parser=DatagramParser(mav), max_rate_hz=max_rate,
              signed=signed)
    if lc.remote_port > 0:
        ln.peers.append((lc.remote_host, lc.remote_port))
    return ln


class Links:
    """Every link of the sim (``all``; ``api``: the API link or None) and what is done on all of them.

    ``tlog`` (set by the server, or None) records every frame sent, stamped ``boot_unix_us`` + the
    sim time of ``clock`` (anything with ``now_us``)."""

    MAX_PEERS = 8

    def __init__(self, links: list[Link], clock, boot_unix_us: int, counters: Counter,
                 statustext_interval_s: float):
        self.all = links
        self.api = next((ln for ln in links if ln.role == "api"), None)
        self.clock = clock
        self.boot_unix_us = boot_unix_us
        self.counters = counters
        self.statustext_interval_s = statustext_interval_s
        self.tlog = None
        self.sent = 0
        self._text_last: dict[str, tuple[float, int]] = {}
        self._text_id = 0
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._wake_w.setblocking(False)
        self._select_list = [ln.sock for ln in links] + [self._wake_r]

    # -- sending
    def send(self, ln: Link, buf: bytes) -> None:
        """A packed frame to every peer of ``ln``."""
        for addr in ln.peers:
            try:
                ln.sock.sendto(buf, addr)
            except OSError as exc:          # nobody listening, buffer full: telemetry is best-effort
                self.counters["send_error." + type(exc).__name__] += 1
        self.sent += 1
        if self.tlog is not None:
            self.tlog.write(self.boot_unix_us + self.clock.now_us, buf)

    def send_to(self, ln: Link, buf: bytes, addr) -> None:
        """A packed frame to one address (a reply)."""
        try:
            ln.sock.sendto(buf, addr)
        except OSError as exc:
            self.counters["send_error." + type(exc).__name__] += 1
        self.sent += 1
        if self.tlog is not None:
            self.tlog.write(self.boot_unix_us + self.clock.now_us, buf)

    @staticmethod
    def pack(ln: Link, msg) -> bytes:
        # unsigned links: fc_common.fastmav (the message's own struct and fastcrc, byte-identical)
        buf = msg.pack(ln.mav) if ln.signed or not _fast_available else _fast_pack(ln.mav, msg)
        ln.mav.seq = (ln.mav.seq + 1) & 0xFF
        return buf

    def emit(self, ln: Link, msg, addr=None) -> None:
        """A pymavlink message packed for ``ln``, to its peers or to ``addr``."""
        buf = self.pack(ln, msg)
        if addr is None:
            self.send(ln, buf)
        else:
            self.send_to(ln, buf, addr)

    def broadcast(self, builder) -> None:
        """``builder()`` (a new message each time) on every link."""
        for ln in self.all:
            self.emit(ln, builder())

    def statustext(self, severity: int, text: str, key: str | None = None) -> None:
        """STATUSTEXT on every link; with ``key``, at most one per ``statustext_interval_s`` (sim or
        wall time, whichever passed first) per key."""
        if key is not None:
            iv = self.statustext_interval_s
            now_w = time.monotonic()
            last = self._text_last.get(key)
            if last is not None and (now_w - last[0] < iv and (self.clock.now_us - last[1]) * 1e-6 < iv):
                self.counters["statustext_suppressed"] += 1
                return
            self._text_last[key] = (now_w, self.clock.now_us)
        _log.log(logging.WARNING if severity <= 4 else logging.INFO, "STATUSTEXT: %s", text)
        raw = text.encode("utf-8", "replace")[:50 * 8]
        if len(raw) <= 50:
            self.broadcast(lambda: M.MAVLink_statustext_message(severity, raw, 0, 0))
            return
        # MAVLink 2 chunking: same id (non-zero) for every chunk, chunk_seq 0.., last chunk < 50 bytes
        self._text_id = self._text_id % 65535 + 1
        chunks = [raw[i:i + 50] for i in range(0, len(raw), 50)]
        if len(chunks[-1]) == 50:
            chunks.append(b"")
        for seq, part in enumerate(chunks):
            self.broadcast(lambda part=part, seq=seq: M.MAVLink_statustext_message(severity, part, self._text_id, seq))

    # -- peers and receiving
    def add_peer(self, ln: Link, addr) -> None:
        if len(ln.peers) >= self.MAX_PEERS:
            ln.peers.pop(1 if ln.cfg.remote_port > 0 else 0)     # the configured remote stays
        ln.peers.append(addr)
        _log.info("link %s: new peer %s:%d", ln.role, *addr)

    def wait_readable(self, timeout_s: float) -> list[Link]:
        """Links with datagrams waiting (after at most ``timeout_s``; sooner after ``wake()``);
        nothing is read."""
        try:
            r, _, _ = select.select(self._select_list, [], [], max(0.0, timeout_s))
        except InterruptedError:
            return []
        if not r:
            return []
        if self._wake_r in r:
            try:
                self._wake_r.recv(64)
            except OSError:
                pass
        return [ln for ln in self.all if ln.sock in r]

    def wake(self) -> None:
        """End a ``wait_readable`` now (signal-safe)."""
        try:
            self._wake_w.send(b"x")
        except OSError:
            pass

    def close(self) -> None:
        for ln in self.all:
            ln.sock.close()
        self._wake_r.close()
        self._wake_w.close()
