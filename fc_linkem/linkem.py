"""``fc-linkem``: a seeded UDP link emulator, as a library and as a proxy process.

Topology::

    endpoint A  <--UDP-->  [a-socket]  linkem  [b-socket]  <--UDP-->  endpoint B
                           a_to_b: A's datagrams are impaired, then sent to B from the b-socket
                           b_to_a: B's datagrams are impaired, then sent to A from the a-socket

Endpoint URLs (as in pymavlink; IPv4, host names resolved once at start):

* ``udpin:HOST:PORT`` (alias ``udp:``): linkem binds HOST:PORT and waits; the peer is whoever wrote
  to that socket last (so replies go to the last seen address). Port 0 binds a free port; the bound
  address is logged and written to the stats file (``a.local`` / ``b.local``).
* ``udpout:HOST:PORT``: linkem sends to HOST:PORT from its own socket (bound to an ephemeral port
  at start, so the far end can answer it); datagrams from anyone arriving on that socket are taken.

E.g. the sim sending to 127.0.0.1:14560 and the daemon listening on 14540::

    fc-linkem --a udpin:127.0.0.1:14560 --b udpout:127.0.0.1:14540 --drop 0.1 --delay-ms 50 \\
              --jitter-ms 20 --outage 10:2 --seed 7 --stats out/linkem.json

With ``udpout`` on both sides nothing flows until one endpoint writes to linkem's ephemeral port,
which it cannot know: give at least one side as ``udpin``. Only whole datagrams are handled (UDP
carries whole MAVLink frames); datagrams are never split or merged.

Impairments, per direction and independent (:class:`DirectionConfig`), applied in this order:
outage (scheduled windows from proxy start, nothing passes), Gilbert–Elliott burst loss, random
drop, message throttle, queue limit, corruption, rate limit (serialisation at ``rate_bps``), delay + jitter,
explicit reordering (hold back by ``reorder_ms``), duplication; a datagram whose release would
fall inside an outage is dropped as well (nothing passes during an outage). Every impairment draws
from its own ``random.Random`` stream (seeded from the seed, the direction and the impairment's name) once per
received datagram, whether or not an earlier stage already dropped it: the decisions for datagram
*k* depend only on the seed and the arrival sequence (not on arrival times, except for outages and
the queue limit), and enabling one impairment never changes the decisions of another.

:class:`Impairment` is pure and clock-free: ``process(datagram, now_s)`` returns the list of
``(release_time_s, bytes)`` to deliver (empty when dropped, two items when duplicated). The proxy
(:class:`LinkProxy`) wraps two of them in a ``select`` loop with a timer heap; no threads.

Counters per direction (:class:`Counters`): ``received``, ``forwarded`` (scheduled for delivery,
duplicates included), ``dropped_random``, ``dropped_burst``, ``dropped_outage``, ``queue_overflow``,
``duplicated``, ``corrupted``, ``reordered`` (held back by explicit reordering), ``delayed``
(released later than received). Invariant:
``received == forwarded - duplicated + dropped_random + dropped_burst + dropped_outage + dropped_throttle
+ queue_overflow``.
The proxy adds ``sent`` (written to the socket), ``send_errors``, ``no_peer`` (no address known
for a udpin peer yet: discarded), ``pending`` (scheduled, not yet released; discarded at exit) and
``out_of_order`` (released after a datagram that arrived later); once everything is released
``forwarded == sent + send_errors + no_peer``.

Stats file (``--stats PATH``, JSON, rewritten atomically at start, every ``stats_interval_s`` and at
exit): ``{"final": bool, "uptime_s", "seed", "a": {"url", "mode", "local", "peer"}, "b": {...},
"a_to_b": {counters}, "b_to_a": {counters}}``; ``a.local`` / ``b.local`` are the addresses the
endpoints talk to (useful with port 0).

Exit status: 0 (also on SIGTERM/SIGINT, after writing the final stats), 2 bad configuration or
usage (the message names the file or flag, the key and the allowed range), 1 an endpoint could not
be opened (address in use, unknown host) or the final stats file could not be written.
"""
from __future__ import annotations

import argparse
import heapq
import json
import logging
import math
import os
import random
import select
import signal
import socket
import sys
import tempfile
import time
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from fc_common.schema import ConfigError, describe, load_file, load_mapping, param, replace_path

__all__ = ["BurstConfig", "OutageConfig", "ThrottleConfig", "DirectionConfig", "LinkemConfig", "Counters",
           "Impairment", "Endpoint", "parse_url", "LinkProxy", "load_config", "build_parser", "main"]

log = logging.getLogger("fc_linkem.linkem")

DIRECTIONS = ("a_to_b", "b_to_a")


# ---------------------------------------------------------------- configuration
def _p(default: float, doc: str) -> Any:
    return param(default, lo=0.0, hi=1.0, doc=doc)


def _ms(default: float, doc: str) -> Any:
    return param(default, lo=0.0, hi=60_000.0, unit="ms", doc=doc)


@dataclass(frozen=True)
class BurstConfig:
    """Gilbert–Elliott two-state loss. The chain steps once per received datagram (to the next
    state), then the datagram is lost with the new state's loss probability. With loss_good = 0 and
    loss_bad = 1 the mean burst length is 1 / p_bad_good and the mean loss rate
    p_good_bad / (p_good_bad + p_bad_good). Starts in the good state."""
    p_good_bad: float = _p(0.0, "probability per datagram of going from the good to the bad state (0: off)")
    p_bad_good: float = _p(1.0, "probability per datagram of going from the bad to the good state")
    loss_good: float = _p(0.0, "loss probability in the good state")
    loss_bad: float = _p(1.0, "loss probability in the bad state")

    @property
    def enabled(self) -> bool:
        return self.p_good_bad > 0.0 or self.loss_good > 0.0


@dataclass(frozen=True)
class OutageConfig:
    """A scheduled outage: nothing passes in [start_s, start_s + duration_s) from proxy start."""
    start_s: float = param(lo=0.0, hi=1e7, unit="s", doc="start, seconds after proxy start")
    duration_s: float = param(lo=0.0, hi=1e7, lo_open=True, unit="s", doc="length of the outage")


@dataclass(frozen=True)
class ThrottleConfig:
    """One MAVLink message throttled to a rate: what a router's stream-rate request or a link's
    bandwidth does to one stream while the others flow (e.g. ArduPilot behind MAVProxy:
    LOCAL_POSITION_NED at 4 Hz, ATTITUDE_QUATERNION untouched). The datagram's first frame's message
    id is read (MAVLink 1 and 2); within [start_s, start_s + duration_s) from proxy start, a datagram of
    that id passes only when a 1/rate_hz slot is free, the others are dropped (``dropped_throttle``).
    No random draw: throttling changes no other impairment's decisions."""
    msg_id: int = param(lo=0, hi=(1 << 24) - 1, doc="MAVLink message id, e.g. 32 LOCAL_POSITION_NED")
    rate_hz: float = param(lo=0.0, hi=1e5, unit="Hz", doc="the most that pass per second (0: none)")
    start_s: float = param(0.0, lo=0.0, hi=1e7, unit="s", doc="from this long after proxy start")
    duration_s: float = param(0.0, lo=0.0, hi=1e7, unit="s", doc="for this long (0: for ever)")


@dataclass(frozen=True)
class DirectionConfig:
    """Impairments of one direction (a_to_b or b_to_a). All off by default."""
    drop: float = _p(0.0, "independent random loss probability per datagram")
    burst: BurstConfig = param(default_factory=BurstConfig)
    delay_ms: float = _ms(0.0, "base one-way delay added to every datagram")
    jitter_ms: float = _ms(0.0, "jitter: half-width (uniform) or standard deviation (normal); "
                                "the total added delay is clamped at 0")
    jitter_dist: str = param("uniform", choices=("uniform", "normal"), doc="jitter distribution")
    preserve_order: bool = param(False, doc="never let jitter reorder datagrams (FIFO release); "
                                            "explicit reordering still reorders")
    reorder: float = _p(0.0, "probability of holding a datagram back by reorder_ms (later ones overtake it)")
    reorder_ms: float = _ms(10.0, "extra delay of a held-back datagram")
    duplicate: float = _p(0.0, "probability of sending a datagram twice")
    duplicate_gap_ms: float = _ms(0.0, "the copy follows the original after this gap")
    corrupt: float = _p(0.0, "probability per datagram of corrupting it")
    corrupt_bytes: int = param(1, lo=1, hi=65535, doc="bytes changed in a corrupted datagram (distinct "
                                                     "positions; at most its length)")
    corrupt_kind: str = param("byte", choices=("byte", "bit"),
                              doc="byte: XOR each chosen byte with a random non-zero mask; bit: flip one bit of it")
    outages: tuple[OutageConfig, ...] = param((), doc="scheduled outages (list of {start_s, duration_s})")
    throttles: tuple[ThrottleConfig, ...] = param((), doc="messages throttled to a rate (list of {msg_id, rate_hz, "
                                                          "start_s, duration_s})")
    rate_bps: float = param(0.0, lo=0.0, hi=1e11, unit="bit/s",
                            doc="link rate: each datagram occupies the link len*8/rate_bps s (0: unlimited)")
    queue_max: int = param(10_000, lo=0, hi=10_000_000,
                           doc="datagrams held at once (waiting for the link or in delay); beyond it "
                               "arrivals are dropped as queue_overflow (0: unlimited)")


@dataclass(frozen=True)
class LinkemConfig:
    """The whole emulator: endpoints, seed and the two directions."""
    a: str = param("", doc="endpoint A URL (udpin:HOST:PORT or udpout:HOST:PORT); --a overrides")
    b: str = param("", doc="endpoint B URL; --b overrides")
    seed: int = param(0, lo=0, hi=2**63 - 1, doc="seed of every random decision")
    stats_interval_s: float = param(1.0, lo=0.05, hi=3600.0, unit="s", doc="period of the stats file rewrite")
    a_to_b: DirectionConfig = param(default_factory=DirectionConfig)
    b_to_a: DirectionConfig = param(default_factory=DirectionConfig)


def load_config(path: str | Path | None = None) -> LinkemConfig:
    """The configuration in ``path`` (YAML), or the defaults (everything off)."""
    if path is None:
        return load_mapping(LinkemConfig, {}, "(defaults)")
    return load_file(LinkemConfig, path)


# ---------------------------------------------------------------- the impairment model
COUNTER_NAMES = ("received", "forwarded", "dropped_random", "dropped_burst", "dropped_outage",
                 "queue_overflow", "duplicated", "corrupted", "reordered", "delayed", "dropped_throttle")


class Counters:
    """What one direction's model decided (see the module docstring for the invariant)."""
    __slots__ = COUNTER_NAMES

    def __init__(self) -> None:
        for n in COUNTER_NAMES:
            setattr(self, n, 0)

    def as_dict(self) -> dict[str, int]:
        return {n: getattr(self, n) for n in COUNTER_NAMES}

    def __repr__(self) -> str:
        return "Counters(" + ", ".join(f"{k}={v}" for k, v in self.as_dict().items()) + ")"


def _rng(seed: int, direction: str, stream: str) -> random.Random:
    # str seeds are hashed with SHA-512 (random.seed version 2): stable across runs and platforms
    return random.Random(f"linkem:{seed}:{direction}:{stream}")


class Impairment:
    """One direction's impairments: pure, clock-free, seeded.

    ``process(datagram, now_s)`` takes a datagram arriving at ``now_s`` (seconds on any monotonic
    clock whose 0 is the proxy start: outages are scheduled on it) and returns the datagrams to
    deliver as ``[(release_time_s, bytes), ...]`` in release order (``release_time_s >= now_s``).
    """

    def __init__(self, cfg: DirectionConfig, seed: int = 0, direction: str = "a_to_b"):
        self.cfg = cfg
        self.direction = direction
        self.counters = Counters()
        self._p_drop = cfg.drop
        b = cfg.burst
        self._burst_on = b.enabled
        self._ge = (b.p_good_bad, b.p_bad_good, b.loss_good, b.loss_bad)
        self.burst_bad = False                           # Gilbert–Elliott state (True: bad)
        self._delay_s = cfg.delay_ms / 1000.0
        self._jitter_s = cfg.jitter_ms / 1000.0
        self._normal = cfg.jitter_dist == "normal"
        self._reorder_s = cfg.reorder_ms / 1000.0
        self._dup_gap_s = cfg.duplicate_gap_ms / 1000.0
        self._outages = tuple(sorted((o.start_s, o.start_s + o.duration_s) for o in cfg.outages))
        self._s_per_bit = 1.0 / cfg.rate_bps if cfg.rate_bps > 0 else 0.0
        self._queue_max = cfg.queue_max
        self._pending: list[float] = []                  # heap of release times (for queue_max)
        self._link_free_s = -math.inf                    # rate limiter: link busy until
        self._last_release_s = -math.inf                 # preserve_order
        self._r_drop = _rng(seed, direction, "drop")
        self._r_burst = _rng(seed, direction, "burst")
        self._r_delay = _rng(seed, direction, "delay")
        self._r_reorder = _rng(seed, direction, "reorder")
        self._r_dup = _rng(seed, direction, "duplicate")
        self._r_corrupt = _rng(seed, direction, "corrupt")
        # msg id -> [start, end, period, next free slot]
        self._throttles = {t.msg_id: [t.start_s, t.start_s + t.duration_s if t.duration_s > 0 else math.inf,
                                      1.0 / t.rate_hz if t.rate_hz > 0 else math.inf, -math.inf]
                           for t in cfg.throttles}
        # nothing to do at all: the fast path
        self.passthrough = (cfg.drop == 0.0 and not self._burst_on and cfg.delay_ms == 0.0
                            and cfg.jitter_ms == 0.0 and cfg.reorder == 0.0 and cfg.duplicate == 0.0
                            and cfg.corrupt == 0.0 and not cfg.outages and cfg.rate_bps == 0.0
                            and not cfg.throttles)

    # -- single decisions (each impairment's own stream) -------------------------------------------
    def _burst_lost(self) -> bool:
        p_gb, p_bg, l_g, l_b = self._ge
        r = self._r_burst
        if self.burst_bad:
            if r.random() < p_bg:
                self.burst_bad = False
        elif r.random() < p_gb:
            self.burst_bad = True
        loss = l_b if self.burst_bad else l_g
        return r.random() < loss

    def _added_delay(self) -> float:
        if self._jitter_s > 0.0:
            if self._normal:
                d = self._delay_s + self._r_delay.gauss(0.0, self._jitter_s)
            else:
                d = self._delay_s + self._r_delay.uniform(-self._jitter_s, self._jitter_s)
            return d if d > 0.0 else 0.0
        return self._delay_s

    def _corruption(self, n: int) -> list[tuple[int, int]] | None:
        """(position, XOR mask) pairs, or None; drawn for every received datagram."""
        r = self._r_corrupt
        if r.random() >= self.cfg.corrupt or n == 0:
            return None
        k = min(self.cfg.corrupt_bytes, n)
        positions = r.sample(range(n), k)
        if self.cfg.corrupt_kind == "bit":
            return [(p, 1 << r.randrange(8)) for p in positions]
        return [(p, r.randrange(1, 256)) for p in positions]

    def add_outage(self, start_s: float, duration_s: float) -> None:
        """An outage from ``start_s`` (proxy clock) for ``duration_s``, beside the scheduled ones
        (``--outage-on-signal``: a test starts one at the moment it chooses)."""
        self._outages = tuple(sorted(self._outages + ((start_s, start_s + duration_s),)))
        self.passthrough = False

    def _throttled(self, data: bytes, now_s: float) -> bool:
        """The datagram's first frame is of a throttled message whose next slot is not free yet."""
        n = len(data)
        if n >= 10 and data[0] == 0xFD:
            mid = data[7] | data[8] << 8 | data[9] << 16
        elif n >= 6 and data[0] == 0xFE:
            mid = data[5]
        else:
            return False
        t = self._throttles.get(mid)
        if t is None or not t[0] <= now_s < t[1]:
            return False
        period = t[2]
        if now_s < t[3]:
            return True
        # the next slot a period on (kept on the grid while the stream is faster than the rate)
        t[3] = t[3] + period if now_s - t[3] < period else now_s + period
        return False

    def in_outage(self, t: float) -> bool:
        for start, end in self._outages:
            if t < start:
                return False
            if t < end:
                return True
        return False

    # -- the pipeline --------------------------------------------------------------------------------
    def process(self, data: bytes, now_s: float) -> list[tuple[float, bytes]]:
        c = self.counters
        c.received += 1
        if self.passthrough:
            c.forwarded += 1
            return [(now_s, data)]
        cfg = self.cfg
        # every enabled impairment draws for every datagram (stable decisions, see module doc)
        lost_burst = self._burst_lost() if self._burst_on else False
        lost_random = self._r_drop.random() < self._p_drop if self._p_drop > 0.0 else False
        delay = self._added_delay()
        held = self._r_reorder.random() < cfg.reorder if cfg.reorder > 0.0 else False
        dup = self._r_dup.random() < cfg.duplicate if cfg.duplicate > 0.0 else False
        flips = self._corruption(len(data)) if cfg.corrupt > 0.0 else None

        if self._outages and self.in_outage(now_s):
            c.dropped_outage += 1
            return []
        if lost_burst:
            c.dropped_burst += 1
            return []
        if lost_random:
            c.dropped_random += 1
            return []
        if self._throttles and self._throttled(data, now_s):
            c.dropped_throttle += 1
            return []
        pending = self._pending
        if self._queue_max:
            while pending and pending[0] <= now_s:
                heapq.heappop(pending)
            if len(pending) >= self._queue_max:
                c.queue_overflow += 1
                return []
        if flips:
            buf = bytearray(data)
            for pos, mask in flips:
                buf[pos] ^= mask
            data = bytes(buf)
        # serialisation on a rate-limited link, then propagation delay (+ jitter)
        tx_s = len(data) * 8 * self._s_per_bit
        t = now_s
        if tx_s:
            t = max(t, self._link_free_s) + tx_s
            self._link_free_s = t
        release = t + delay
        if held:
            release += self._reorder_s
        elif cfg.preserve_order and release < self._last_release_s:
            release = self._last_release_s
        if self._outages and self.in_outage(release):   # it would emerge during an outage
            c.dropped_outage += 1
            return []
        out = [(release, data)]
        if dup and not (self._queue_max and len(pending) + 2 > self._queue_max):
            if tx_s:
                self._link_free_s += tx_s
            copy_release = release + self._dup_gap_s + tx_s
            if not (self._outages and self.in_outage(copy_release)):
                out.append((copy_release, data))
                c.duplicated += 1
        if held:
            c.reordered += 1
        elif cfg.preserve_order:
            self._last_release_s = out[-1][0]
        if flips:
            c.corrupted += 1
        if release > now_s:
            c.delayed += 1
        c.forwarded += len(out)
        if self._queue_max:
            for r, _ in out:
                heapq.heappush(pending, r)
        return out


# ---------------------------------------------------------------- endpoints
def parse_url(url: str, source: str = "--a", key: str = "a") -> tuple[str, str, int]:
    """``udpin:HOST:PORT`` / ``udp:HOST:PORT`` / ``udpout:HOST:PORT`` -> (mode, host, port)."""
    kind, sep, rest = url.partition(":")
    host, sep2, port_s = rest.rpartition(":")
    allowed = "udpin:HOST:PORT, udp:HOST:PORT (same as udpin) or udpout:HOST:PORT"
    if not sep or not sep2 or kind not in ("udpin", "udp", "udpout") or not host:
        raise ConfigError(source, key, f"bad endpoint URL {url!r} (allowed: {allowed})")
    try:
        port = int(port_s)
    except ValueError:
        raise ConfigError(source, key, f"bad port in {url!r} (allowed: an integer 0..65535)") from None
    if not 0 <= port <= 65535 or (kind == "udpout" and port == 0):
        raise ConfigError(source, key, f"port {port} out of range in {url!r} "
                                       f"(allowed: {'1' if kind == 'udpout' else '0'}..65535)")
    return ("udpout" if kind == "udpout" else "udpin"), host, port


def _addr_text(addr: tuple[str, int] | None) -> str | None:
    return f"{addr[0]}:{addr[1]}" if addr else None


class Endpoint:
    """One side's socket: ``udpin`` binds and answers the last sender; ``udpout`` sends to a fixed
    address from an ephemeral port."""

    def __init__(self, name: str, url: str):
        self.name, self.url = name, url
        self.mode, host, port = parse_url(url, f"--{name}", name)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            for opt in (socket.SO_RCVBUF, socket.SO_SNDBUF):
                try:
                    self.sock.setsockopt(socket.SOL_SOCKET, opt, 1 << 20)
                except OSError:
                    pass
            addr = socket.gethostbyname(host)
            if self.mode == "udpin":
                self.sock.bind((addr, port))
                self.peer: tuple[str, int] | None = None
            else:
                self.sock.bind(("127.0.0.1" if addr.startswith("127.") else "0.0.0.0", 0))
                self.peer = (addr, port)
            self.sock.setblocking(False)
        except OSError:
            self.sock.close()
            raise
        self.local = self.sock.getsockname()

    def close(self) -> None:
        self.sock.close()

    def info(self) -> dict[str, Any]:
        return {"url": self.url, "mode": self.mode, "local": _addr_text(self.local), "peer": _addr_text(self.peer)}


# ---------------------------------------------------------------- the proxy
PROXY_COUNTER_NAMES = ("sent", "send_errors", "no_peer", "pending", "out_of_order")


class LinkProxy:
    """Two endpoints, two :class:`Impairment` models, one ``select`` loop and a timer heap.

    ``run(duration_s)`` returns when ``request_stop()`` is called (safe from a signal handler) or
    after ``duration_s``; the stats file (if any) is written at start, every ``stats_interval_s``
    and at exit (``final: true``), each time atomically (temporary file + rename)."""

    RECV_BATCH = 256          # datagrams read from one socket before timers get a turn

    def __init__(self, cfg: LinkemConfig, a_url: str | None = None, b_url: str | None = None,
                 stats_path: str | Path | None = None, clock: Callable[[], float] = time.monotonic,
                 config_source: str = "config"):
        self.cfg = cfg
        sources = {"a": "--a" if a_url else config_source, "b": "--b" if b_url else config_source}
        a_url = a_url or cfg.a
        b_url = b_url or cfg.b
        if not a_url:
            raise ConfigError("--a", "a", "endpoint A URL required (--a or 'a' in the config)")
        if not b_url:
            raise ConfigError("--b", "b", "endpoint B URL required (--b or 'b' in the config)")
        parse_url(a_url, sources["a"], "a")
        parse_url(b_url, sources["b"], "b")
        self.clock = clock
        self.stats_path = Path(stats_path) if stats_path else None
        self.models = {d: Impairment(getattr(cfg, d), cfg.seed, d) for d in DIRECTIONS}
        self.extra = {d: dict.fromkeys(PROXY_COUNTER_NAMES, 0) for d in DIRECTIONS}
        self.a = Endpoint("a", a_url)
        try:
            self.b = Endpoint("b", b_url)
        except BaseException:
            self.a.close()
            raise
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._wake_w.setblocking(False)
        self._stop = False
        self._outage_request: float | None = None
        self._heap: list[tuple[float, int, int, int, bytes]] = []
        self._seq = 0
        self._arrivals = [0, 0]                      # per direction: arrival index
        self._max_sent = [-1, -1]                    # per direction: highest arrival index sent
        self._out_ends = (self.b, self.a)            # a_to_b leaves through b, b_to_a through a
        self._extra_by_index = tuple(self.extra[d] for d in DIRECTIONS)
        self.t0 = clock()
        self.final = False
        self._stats_failed = False
        self.final_stats_written = False
        log.info("A %s (%s) <-> B %s (%s), seed %d", a_url, _addr_text(self.a.local),
                 b_url, _addr_text(self.b.local), cfg.seed)

    # -- control --------------------------------------------------------------------------------
    def request_outage(self, duration_s: float) -> None:
        """Start an outage of both directions now (safe from a signal handler: taken by the loop)."""
        self._outage_request = duration_s
        try:
            self._wake_w.send(b"o")
        except OSError:
            pass

    def request_stop(self) -> None:
        self._stop = True
        try:
            self._wake_w.send(b"x")
        except OSError:
            pass

    def close(self) -> None:
        for s in (self.a, self.b):
            s.close()
        self._wake_r.close()
        self._wake_w.close()

    # -- stats ----------------------------------------------------------------------------------
    def stats(self) -> dict[str, Any]:
        pending = [0, 0]
        for item in self._heap:
            pending[item[2]] += 1
        out: dict[str, Any] = {"final": self.final, "uptime_s": round(self.clock() - self.t0, 6),
                               "seed": self.cfg.seed, "a": self.a.info(), "b": self.b.info()}
        for i, d in enumerate(DIRECTIONS):
            self.extra[d]["pending"] = pending[i]
            out[d] = {**self.models[d].counters.as_dict(), **self.extra[d]}
        return out

    def write_stats(self) -> bool:
        """Write the stats file atomically (temporary file in the same directory + rename); a
        failure is logged (once until it works again) and does not stop the proxy."""
        if self.stats_path is None:
            return False
        data = json.dumps(self.stats(), indent=2) + "\n"
        p = self.stats_path
        tmp = None
        try:
            p.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
            with os.fdopen(fd, "w") as f:
                f.write(data)
            os.replace(tmp, p)
        except OSError as exc:
            if tmp is not None:
                try:
                    os.unlink(tmp)
                except OSError:
                    pass
            if not self._stats_failed or self.final:
                log.error("cannot write the stats file %s: %s", p, exc)
            self._stats_failed = True
            return False
        self._stats_failed = False
        return True

    def summary(self) -> str:
        parts = []
        for d in DIRECTIONS:
            c, e = self.models[d].counters, self.extra[d]
            parts.append(f"{d}: received {c.received} sent {e['sent']} dropped "
                         f"{c.dropped_random}/{c.dropped_burst}/{c.dropped_outage}/{c.queue_overflow} "
                         f"(random/burst/outage/queue) dup {c.duplicated} corrupt {c.corrupted} "
                         f"reordered {c.reordered} delayed {c.delayed} pending {e['pending']}")
        return "done after %.1f s; " % (self.clock() - self.t0) + "; ".join(parts)

    # -- the loop -------------------------------------------------------------------------------
    def _send(self, di: int, idx: int, data: bytes) -> None:
        extra = self._extra_by_index[di]
        ep = self._out_ends[di]
        if idx < self._max_sent[di]:
            extra["out_of_order"] += 1
        else:
            self._max_sent[di] = idx
        if ep.peer is None:
            extra["no_peer"] += 1
            return
        try:
            ep.sock.sendto(data, ep.peer)
            extra["sent"] += 1
        except OSError as exc:
            extra["send_errors"] += 1
            if extra["send_errors"] in (1, 10, 100, 1000) or extra["send_errors"] % 10000 == 0:
                log.warning("%s: send to %s failed (%s; %d so far)", DIRECTIONS[di],
                            _addr_text(ep.peer), exc, extra["send_errors"])

    def _send_due(self, now: float) -> None:
        heap, send = self._heap, self._send
        while heap and heap[0][0] <= now:
            _, _, di, idx, data = heapq.heappop(heap)
            send(di, idx, data)

    def _receive(self, ep: Endpoint, di: int) -> None:
        model = self.models[DIRECTIONS[di]]
        sock, clock, t0, heap = ep.sock, self.clock, self.t0, self._heap
        udpin = ep.mode == "udpin"
        for _ in range(self.RECV_BATCH):
            try:
                data, addr = sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:                  # e.g. ICMP port unreachable reported late
                log.debug("%s: receive error %s", ep.name, exc)
                continue
            if udpin and addr != ep.peer:
                if ep.peer is not None:
                    log.info("%s: peer changed %s -> %s", ep.name, _addr_text(ep.peer), _addr_text(addr))
                else:
                    log.info("%s: peer %s", ep.name, _addr_text(addr))
                ep.peer = addr
            idx = self._arrivals[di]
            self._arrivals[di] = idx + 1
            now = clock() - t0
            for release, out in model.process(data, now):
                if release <= now and not heap:     # due now, nothing queued before it: send
                    self._send(di, idx, out)
                else:
                    self._seq += 1
                    heapq.heappush(heap, (release, self._seq, di, idx, out))

    def run(self, duration_s: float | None = None) -> None:
        a_sock, b_sock, wake = self.a.sock, self.b.sock, self._wake_r
        rlist = [a_sock, b_sock, wake]
        interval = self.cfg.stats_interval_s
        end = math.inf if duration_s is None else duration_s
        next_stats = 0.0
        try:
            while not self._stop:
                now = self.clock() - self.t0
                if now >= end:
                    break
                if now >= next_stats:
                    self.write_stats()
                    next_stats = now + interval
                wake_at = min(end, next_stats)
                if self._heap and self._heap[0][0] < wake_at:
                    wake_at = self._heap[0][0]
                timeout = max(0.0, wake_at - now)
                readable, _, _ = select.select(rlist, [], [], timeout)
                for s in readable:
                    if s is a_sock:
                        self._receive(self.a, 0)
                    elif s is b_sock:
                        self._receive(self.b, 1)
                    else:
                        try:
                            wake.recv(64)
                        except OSError:
                            pass
                if self._outage_request is not None:
                    dur, self._outage_request = self._outage_request, None
                    t = self.clock() - self.t0
                    for m in self.models.values():
                        m.add_outage(t, dur)
                    log.info("outage of %.3g s from t = %.3f s (signal)", dur, t)
                if self._heap:
                    self._send_due(self.clock() - self.t0)
        finally:
            self.final = True
            self.final_stats_written = self.write_stats()
            log.info("%s", self.summary())


# ---------------------------------------------------------------- command line
def _flag(key: str) -> str:
    return key.replace(".", "-").replace("_", "-")


def _direction_keys() -> list[tuple[str, str, str, type]]:
    """(dotted key, allowed, doc, scalar type) of every DirectionConfig scalar except outages."""
    hints = dict(typing.get_type_hints(DirectionConfig))
    hints.update({f"burst.{k}": v for k, v in typing.get_type_hints(BurstConfig).items()})
    return [(key, allowed, doc, hints[key]) for key, allowed, doc in describe(DirectionConfig)
            if key not in ("outages", "throttles")]


def _parse_throttle(text: str) -> dict[str, float]:
    parts = text.split(":")
    try:
        if len(parts) not in (2, 4):
            raise ValueError
        out = {"msg_id": int(parts[0]), "rate_hz": float(parts[1])}
        if len(parts) == 4:
            out.update(start_s=float(parts[2]), duration_s=float(parts[3]))
        return out
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected MSG_ID:HZ[:START_S:DURATION_S], got {text!r}") from None


def _parse_outage(text: str) -> dict[str, float]:
    start, sep, dur = text.partition(":")
    try:
        if not sep:
            raise ValueError
        return {"start_s": float(start), "duration_s": float(dur)}
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected START_S:DURATION_S, got {text!r}") from None


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="fc-linkem", description="Seeded UDP link emulator between endpoints A and B.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Endpoint URLs: udpin:HOST:PORT (bind, answer the last sender; port 0: any free port), "
               "udp:HOST:PORT (= udpin), udpout:HOST:PORT (send there from an ephemeral port).\n"
               "Every per-direction option X exists as --X (both directions), --ab-X (A to B) and "
               "--ba-X (B to A);\nprecedence: --ab-X/--ba-X over --X over the config file over the defaults.\n"
               "Exit status: 0 (also after SIGTERM/SIGINT), 1 endpoint or stats file error, "
               "2 bad configuration or usage.")
    ap.add_argument("--a", help="endpoint A URL (e.g. udpin:127.0.0.1:14560, where the sim sends)")
    ap.add_argument("--b", help="endpoint B URL (e.g. udpout:127.0.0.1:14540, where the daemon listens)")
    ap.add_argument("--config", help="YAML configuration (see configs/linkem.yaml)")
    ap.add_argument("--seed", type=int, help="seed of every random decision (default 0)")
    ap.add_argument("--stats", help="write the counters as JSON to PATH every second and at exit")
    ap.add_argument("--stats-interval", type=float, dest="stats_interval", metavar="S",
                    help="period of the stats file rewrite (default 1 s)")
    ap.add_argument("--duration", type=float, metavar="S", help="exit 0 after S seconds")
    ap.add_argument("--log-level", default="info", choices=("debug", "info", "warning", "error"))
    ap.add_argument("--outage-on-signal", type=float, metavar="S", dest="outage_on_signal",
                    help="SIGUSR1 starts an outage of S seconds of both directions (a test's chosen moment)")
    g = ap.add_argument_group("per-direction impairments (--X both, --ab-X A to B, --ba-X B to A)")
    for key, allowed, doc, typ in _direction_keys():
        for prefix in ("", "ab-", "ba-"):
            name = f"--{prefix}{_flag(key)}"
            dest = f"dir_{prefix.rstrip('-') or 'both'}__{key}"
            help_text = doc if typ is bool else f"{doc} (allowed: {allowed})"
            if prefix:
                help_text = argparse.SUPPRESS
            if typ is bool:
                g.add_argument(name, dest=dest, action=argparse.BooleanOptionalAction, default=None,
                               help=help_text)
            else:
                metavar = key.split(".")[-1].upper()
                if allowed.startswith("one of "):
                    metavar = "{" + allowed[7:].replace("'", "").replace(" ", "") + "}"
                g.add_argument(name, dest=dest, type=typ, default=None, help=help_text, metavar=metavar)
    for prefix in ("", "ab-", "ba-"):
        g.add_argument(f"--{prefix}outage", dest=f"dir_{prefix.rstrip('-') or 'both'}__outages",
                       type=_parse_outage, action="append", metavar="START:DUR",
                       help=("scheduled outage START_S:DURATION_S from proxy start, repeatable; replaces "
                             "the config's list" if not prefix else argparse.SUPPRESS))
        g.add_argument(f"--{prefix}throttle", dest=f"dir_{prefix.rstrip('-') or 'both'}__throttles",
                       type=_parse_throttle, action="append", metavar="MSG_ID:HZ[:START:DUR]",
                       help=("throttle one MAVLink message to HZ (from START_S for DURATION_S, 0: for ever), "
                             "repeatable; replaces the config's list" if not prefix else argparse.SUPPRESS))
    return ap


def apply_args(cfg: LinkemConfig, args: argparse.Namespace) -> LinkemConfig:
    """The configuration with the command-line overrides applied (each validated, errors naming
    the flag)."""
    if args.seed is not None:
        cfg = _replace(cfg, "seed", args.seed, "--seed")
    if args.stats_interval is not None:
        cfg = _replace(cfg, "stats_interval_s", args.stats_interval, "--stats-interval")
    overrides = []
    for name, value in vars(args).items():
        if not name.startswith("dir_") or value is None:
            continue
        who, key = name[4:].split("__", 1)
        overrides.append((0 if who == "both" else 1, who, key, value))
    overrides.sort(key=lambda o: o[0])            # both first, then per direction
    for _, who, key, value in overrides:
        dirs = DIRECTIONS if who == "both" else (("a_to_b",) if who == "ab" else ("b_to_a",))
        prefix = "" if who == "both" else f"{who}-"
        flag = f"--{prefix}{ {'outages': 'outage', 'throttles': 'throttle'}.get(key) or _flag(key)}"
        for d in dirs:
            cfg = _replace(cfg, f"{d}.{key}", value, flag)
    return cfg


def _replace(cfg: LinkemConfig, dotted: str, value: Any, flag: str) -> LinkemConfig:
    try:
        return replace_path(cfg, dotted, value, flag)
    except ConfigError as exc:
        # replace_path names only the innermost key (e.g. "drop"): give the full dotted key
        parent = dotted.rpartition(".")[0]
        key = exc.key if not parent or exc.key.startswith(parent + ".") else f"{parent}.{exc.key}"
        raise ConfigError(flag, key, exc.message) from None


def _setup_logging(level: str) -> None:
    logging.basicConfig(level=getattr(logging, level.upper(), logging.INFO),
                        format="%(asctime)s %(levelname)-7s %(name)s: %(message)s", stream=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    ap = build_parser()
    try:
        args = ap.parse_args(argv)
    except SystemExit as exc:                      # argparse: 2 on usage errors, 0 on --help
        return int(exc.code or 0)
    _setup_logging(args.log_level)
    try:
        cfg = apply_args(load_config(args.config), args)
        proxy = LinkProxy(cfg, args.a, args.b, args.stats, config_source=args.config or "config")
    except ConfigError as exc:
        log.error("configuration error: %s", exc)
        return 2
    except OSError as exc:
        log.error("cannot open the endpoints: %s", exc)
        return 1
    old = {}
    for sig in (signal.SIGTERM, signal.SIGINT):
        old[sig] = signal.signal(sig, lambda signum, frame: proxy.request_stop())
    if args.outage_on_signal is not None:
        if not args.outage_on_signal > 0:
            log.error("configuration error: --outage-on-signal must be > 0 s, got %g", args.outage_on_signal)
            return 2
        dur = args.outage_on_signal
        old[signal.SIGUSR1] = signal.signal(signal.SIGUSR1, lambda signum, frame: proxy.request_outage(dur))
    try:
        proxy.run(args.duration)
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)
        proxy.close()
    if proxy.stats_path is not None and not proxy.final_stats_written:
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
