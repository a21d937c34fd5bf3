"""The daemon's units (``fc_companion.daemon`` wires them), each testable alone:

* ``clock``      the autopilot's clock (its speed, extrapolation through outages) and TIMESYNC RTT;
* ``commands``   COMMAND_LONG with acknowledgement and retries (MAVSDK's 0.5 s × 3);
* ``params``     parameter reads and writes with read-back, put back when the daemon ends;
* ``readiness``  start-up: what the autopilot must show before we act, stream requests, reports;
* ``envelope``   the companion-side safety envelope (and the autopilot's own fence);
* ``output``     setpoint building per output mode, thrust normalisation, frames;
* ``records``    flight CSV, histories, loop timing, the summary;
* ``mission``    mission phases and failsafes;
* ``loop``       the real-time loop phase-locked to the state stream, and the lockstep loop.
"""
