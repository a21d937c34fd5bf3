"""Autopilot parameters: reads re-requested until answered, writes re-sent until the value read back
matches, and every value the daemon changed put back when it ends (read back too).

Pure bookkeeping: the daemon passes the vehicle view (which decodes PARAM_VALUE as the autopilot
encodes it) and two send functions; times are the daemon's wall clock.
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

from fc_common.params import MAV_PARAM_TYPE_REAL32, encode_param_value

log = logging.getLogger(__name__)


@dataclass
class _Write:
    value: float
    original: float | None
    sent_t: float = -math.inf
    tries: int = 0
    done: bool = False
    failed: bool = False
    restore: bool = True


@dataclass
class ParamManager:
    view: object                       # VehicleView: .params, .param_types, .param_bytewise
    send_read: object                  # f(name) -> None
    send_set: object                   # f(name, encoded_value, param_type) -> None
    retry_s: float = 0.5
    write_retries: int = 5
    _wanted: dict[str, float] = field(default_factory=dict)        # name -> last request time
    _writes: dict[str, _Write] = field(default_factory=dict)
    _given_up: set[str] = field(default_factory=set)
    _background: dict[str, int] = field(default_factory=dict)     # name -> reads left
    _bg_t: float = -math.inf

    # ------------------------------------------------------------------ reads
    def want(self, *names: str) -> None:
        for n in names:
            if n and n not in self._wanted and n not in self.view.params:
                self._wanted[n] = -math.inf

    def background(self, *names: str, tries: int = 5) -> None:
        """Read these too, a few times, without ever counting them as missing."""
        for n in names:
            if n and n not in self.view.params:
                self._background[n] = tries

    def missing(self) -> list[str]:
        return [n for n in self._wanted if n not in self.view.params and n not in self._given_up]

    def give_up(self, names) -> None:
        """Stop waiting for these (the autopilot does not have them: configured values stand)."""
        self._given_up.update(names)

    def get(self, name: str) -> float | None:
        return self.view.params.get(name)

    # ------------------------------------------------------------------ writes
    def set(self, name: str, value: float, restore: bool = True) -> None:
        """Write ``name`` = ``value`` (read it first: its type and original value are needed); the
        original is put back by :meth:`restore_all` unless ``restore`` is false."""
        cur = self.view.params.get(name)
        w = self._writes.get(name)
        if w is not None and not w.done and w.value == value:
            return
        original = w.original if w is not None else cur
        if cur is not None and _same(cur, value) and (w is None or w.done):
            self._writes[name] = _Write(value, original, done=True, restore=restore)
            return
        self._writes[name] = _Write(value, original, restore=restore)
        self.view.params.pop(name, None)              # the next PARAM_VALUE is the read-back

    def confirmed(self, name: str) -> bool:
        w = self._writes.get(name)
        return w is not None and w.done

    def failed(self) -> list[str]:
        return [n for n, w in self._writes.items() if w.failed]

    def pending(self) -> list[str]:
        return [n for n, w in self._writes.items() if not w.done and not w.failed]

    def changed(self) -> dict[str, tuple[float | None, float]]:
        """name -> (original, value written) for every confirmed write that changed a value."""
        return {n: (w.original, w.value) for n, w in self._writes.items()
                if w.done and w.original is not None and not _same(w.original, w.value)}

    def restore_all(self) -> list[str]:
        """Queue writes putting every changed parameter back; returns their names."""
        names = []
        for n, (orig, _val) in self.changed().items():
            if self._writes[n].restore:
                self._writes[n] = _Write(orig, orig, restore=False)
                self.view.params.pop(n, None)
                names.append(n)
        return names

    # ------------------------------------------------------------------ tick
    def poll(self, now: float) -> None:
        """Send the reads and writes that are due; check read-backs."""
        params = self.view.params
        for n, t in list(self._wanted.items()):
            if n in params or n in self._given_up:
                continue
            if now - t >= self.retry_s:
                self._wanted[n] = now
                self.send_read(n)
        if self._background and now - self._bg_t >= self.retry_s:
            self._bg_t = now
            for n, left in list(self._background.items()):
                if n in params or left <= 0:
                    del self._background[n]
                    continue
                self._background[n] = left - 1
                self.send_read(n)
        for n, w in self._writes.items():
            if w.done or w.failed:
                continue
            got = params.get(n)
            if got is not None and w.tries > 0:
                if _same(got, w.value):
                    w.done = True
                    log.info("parameter %s = %g (read back)", n, got)
                    continue
            if now - w.sent_t >= self.retry_s:
                if w.tries >= self.write_retries:
                    w.failed = True
                    log.error("parameter %s: the autopilot did not take %g (read back %s)", n, w.value, got)
                    continue
                ptype = self.view.param_types.get(n, MAV_PARAM_TYPE_REAL32)
                params.pop(n, None)
                self.send_set(n, encode_param_value(w.value, ptype, self.view.param_bytewise), ptype)
                w.sent_t = now
                w.tries += 1


def _same(a: float, b: float) -> bool:
    return abs(a - b) <= 1e-6 * max(1.0, abs(a), abs(b))
