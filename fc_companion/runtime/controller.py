"""The daemon's controller: chosen, designed for the autopilot's inner loop, built off the loop.

``ControllerHost`` owns the controller the daemon flies (``instance``, None until built): its
settings (the configured ones, or the outer loop designed for the autopilot's inner loop, with the
link's delay once TIMESYNC measured it), its construction on a thread (numpy, osqp and the fuzzy
table take a second or more on a busy machine, while the loop keeps servicing the link), the
latency-compensating wrapper, and the build's error (reported by the start-up, never lost on a
thread)."""
from __future__ import annotations

import logging
import threading
import time

log = logging.getLogger("fc_companion.daemon")

# controller.kind → the name the controller registry knows it by (the comparators se3_geometric, indi,
# backstepping, mpc_hinf by their own names)
KIND_NAMES = {"mpfismc_bl": "mpfismc_bl", "ismc_bl": "ismc_bl_kmax", "pid": "pid_cascade"}


class DesignRefused(RuntimeError):
    """The outer loop cannot meet its margins on the inner loop's model: the start-up refuses."""


def _r(v) -> list[float]:
    return [round(x, 3) for x in v]


class ControllerHost:
    def __init__(self, cfg, period_s: float, timesync, apclock, use_apclock: bool, rate, instance=None,
                 sample_rate=None, sample_rate_known=None, reference_at=None):
        self.cfg = cfg
        self.period_s = period_s
        self.timesync = timesync                # its round trip: the link's delay in the design
        self.apclock = apclock
        self.use_apclock = use_apclock
        self.rate = rate                        # () -> the autopilot clock's rate (mission s per wall s)
        self.instance = instance
        self.sample_rate = sample_rate          # () -> the rate the state is delivered at (Hz), or None
        self.sample_rate_known = sample_rate_known   # () -> that rate measured past the stream request
        self.reference_at = reference_at        # (t) -> the mission's reference (design.reference_ahead)
        self.design_rate_hz: float | None = None   # the sample rate the outer loop was designed for
        self.designed = None                    # the settings the design rule chose (or the configured)
        self.error: Exception | None = None
        self._builder: threading.Thread | None = None
        # the inner-loop model from the autopilot's parameters (controller.inner_loop.from_autopilot):
        # the build waits for it (``provide_model``); None where the configuration gives the model
        self.model = None                       # the DerivedInnerLoop given, or None
        self.design_lines: list[str] = []       # the design, as logged before arming
        self._model_given = threading.Event()
        self._give_reference()                  # a controller given ready-made
        if not self.needs_model():
            self._model_given.set()

    def needs_model(self) -> bool:
        """The model is to be derived from the autopilot's parameters at start-up (none configured,
        ``from_autopilot`` set, an output mode with an inner loop, no controller given)."""
        il = self.cfg.controller.inner_loop
        return (self.instance is None and il.from_autopilot and not il.enabled
                and self.cfg.output.mode in ("attitude", "rates"))

    def model_pending(self) -> bool:
        return not self._model_given.is_set()

    def provide_model(self, derived, why: str = "") -> None:
        """The inner-loop model derived from the autopilot's parameters (a DerivedInnerLoop), or None
        (the dialect derives none): identify's conservative guess stands in, said so. The build
        goes on with it."""
        import dataclasses
        from ..identify import CONSERVATIVE
        c = self.cfg.controller
        if derived is None:
            model = dataclasses.replace(CONSERVATIVE, source=f"assumption: identify's conservative guess ({why})")
            log.warning("inner loop: no model from the autopilot's parameters (%s): identify's conservative guess "
                        "tau %s s, delay %s s [assumption]; an identify fragment (--with) gives the vehicle's own",
                        why, list(model.tau_s), list(model.delay_s))
        else:
            model = derived.config
            log.info("inner loop from the autopilot's parameters: %s", model.source)
            for line in derived.lines():
                log.info("  inner loop: %s", line)
        self.model = derived
        self.cfg = dataclasses.replace(self.cfg, controller=dataclasses.replace(c, inner_loop=model))
        self._model_given.set()

    def build(self) -> None:
        """The controller (after the first heartbeat, so that the autopilot sees us quickly)."""
        if self.instance is None:
            from ..control.baselines import make_controller
            kind = self.cfg.controller.kind
            name = KIND_NAMES.get(kind, kind)
            fuzzy = None
            if self.cfg.controller.fuzzy.enabled and name.startswith("mpfismc"):
                from ..fuzzy_cache import cached_fuzzy_slope
                fuzzy = cached_fuzzy_slope(self.cfg.controller.fuzzy)
            self.instance = make_controller(self.settings(), name, self.period_s, fuzzy=fuzzy)
        if self.cfg.loop.compensate_latency and not hasattr(self.instance, "set_link_delay"):
            # latency compensation: the controller flown on the state predicted to when its setpoint
            # takes effect (control.prediction; the improved variant on an autopilot already is one)
            from ..control.prediction import PredictedController
            c = self.cfg.controller
            self.instance = PredictedController(self.instance, c.inner_loop, c.mass_kg, c.gravity_m_s2)
        self._give_reference()

    def _give_reference(self) -> None:
        """``design.reference_ahead: trajectory``: a controller flown on the predicted state reads its
        reference ahead from the mission's trajectory."""
        if self.cfg.controller.design.reference_ahead == "trajectory" and self.reference_at is not None \
                and hasattr(self.instance, "set_reference_source"):
            self.instance.set_reference_source(self.reference_at)

    def settings(self):
        """The controller's settings: the configured ones, or (``controller.design.rule``) the
        outer loop designed for the autopilot's inner loop (controller.inner_loop), with the
        link's one-way delay (TIMESYNC) added to the inner loop's when known."""
        from ..control.inner_loop import apply_design
        c = self.cfg.controller
        rtt = self.timesync.rtt_s
        # the same delay the predictor is told each tick (the daemon's _link_delay): the round trip
        extra = None if rtt is None else rtt * self.rate()
        # the design's sample period (its hold's T/2, its crossover bound): the control period, or
        # the period of the state as it is delivered when that is longer (the loop ticks on each state)
        period = self.period_s
        hz = self.sample_rate() if self.sample_rate is not None else None
        if hz is not None and hz > 0 and 1.0 / hz > 1.001 * period:
            log.info("the outer loop designed for the state as delivered: %.1f Hz (control rate %g Hz)", hz,
                     1.0 / self.period_s)
            period = 1.0 / hz
        self.design_rate_hz = round(1.0 / period, 2)
        designed = apply_design(c, self.cfg.output.mode, period, extra_delay_s=extra)
        if designed is not c and designed.design.applied_for in ("attitude", "rates"):
            from ..control.inner_loop import design_check
            ok, lines, why = design_check(designed, c.inner_loop, self.cfg.output.mode, period,
                                          designed.design.extra_delay_s)
            self.design_lines = lines
            il = c.inner_loop
            log.info("inner loop model [%s]: tau %s s, delay %s s, rate tau %s s, thrust tau %.3f s delay %.3f s, "
                     "tilt %.3f rad", il.source or "controller.inner_loop", list(il.tau_s), list(il.delay_s),
                     list(il.rate_tau_s), il.thrust_tau_s, il.thrust_delay_s, il.tilt_max_rad)
            for line in lines:
                log.info("design: %s", line)
            if not ok:
                raise DesignRefused(why)
        if designed is not c:
            log.info("outer loop designed for the inner loop (%s): lambda %s, k_i %s, beta %s, k_max %s, tilt %.3f rad, "
                     "MPC T_s %.3f s", c.inner_loop.source or "controller.inner_loop",
                     _r(designed.sliding.lam.as_tuple()), _r(designed.sliding.k_i.as_tuple()),
                     _r(designed.sliding.beta.as_tuple()), _r(designed.mpc.k_max.as_tuple()),
                     designed.limits.tilt_max_rad, designed.mpc.sample_time_s)
            if c.kind == "se3_geometric" and designed.design.applied_for in ("attitude", "rates"):
                log.info("geometric controller's outer loop designed for the inner loop: k_pos %s 1/s^2, "
                         "k_vel %s 1/s, tilt %.3f rad", _r(designed.se3.k_pos_1_s2), _r(designed.se3.k_vel_1_s),
                         designed.limits.tilt_max_rad)
        self.designed = designed
        return designed

    def start_building(self) -> None:
        """Build on a thread: a link left unread for seconds overflows its socket buffer, the newest
        datagrams (heartbeats) are the ones lost, and on a SITL's fast clock that reads as a lost
        autopilot. The start-up waits for it (``ready``)."""

        def build():
            try:
                # the model from the autopilot's parameters first (the start-up reads them)
                self._model_given.wait()
                # the design counts the link's delay on the autopilot's clock: give TIMESYNC a moment
                # to measure the round trip, and the autopilot clock its rate (the round trip is wall
                # time: at a SITL's speed-up, or a sim at half real time, rtt × the default rate 1 was
                # the wrong delay — 2× too long at 0.5×, the torque layers 7× too wide)
                if self.cfg.controller.design.rule != "none" or self.cfg.controller.design.predict:
                    t_end = time.monotonic() + 3.0
                    while ((self.timesync.rtt_s is None or (self.use_apclock and not self.apclock.rate_measured))
                           and time.monotonic() < t_end):
                        time.sleep(0.05)
                    # and the state's delivered rate, measured past the stream request (the design's
                    # sample period: its first window still has the autopilot's default rate in it)
                    t_end = time.monotonic() + 2.0
                    while (self.sample_rate_known is not None and not self.sample_rate_known()
                           and time.monotonic() < t_end):
                        time.sleep(0.05)
                self.build()
            except Exception as exc:  # noqa: BLE001 - reported by the start-up, not lost on a thread
                self.error = exc
                log.exception("building the controller failed")

        self._builder = threading.Thread(target=build, name="controller-builder", daemon=True)
        self._builder.start()

    def ready(self) -> bool:
        b = self._builder
        return b is None or not b.is_alive()

    def reset(self) -> None:
        """Integrators, filters and the MPC back to their start (if there is a controller)."""
        if self.instance is not None:
            self.instance.reset()
