"""Real autopilot SITLs in the test suite: PX4 (SIH) and ArduPilot Copter, each in its own namespace.

The builds are not part of the project: a user or a developer makes them from upstream's sources
(README: SITL builds). They are found through two environment variables, else in a default folder
(``default_sitl_home()``: ~/.local/share/fc-companion/sitl/px4 and .../ardupilot):

    PX4_SITL_DIR        PX4's build/px4_sitl_default (bin/px4, etc/), or the checkout it was built in
    ARDUPILOT_SITL_DIR  a folder with bin/arducopter and copter.parm, or an ArduPilot checkout with
                        build/sitl/bin/arducopter (copter.parm from Tools/autotest/default_params/)

Pieces (the SITL tests and the daemon's SITL flights build on them):

    find_px4() / find_ardupilot()     the folder, or None and the reason it is missing
    Namespace                         a private network namespace (loopback up) and a private /tmp,
                                      held by a small holder process (``unshare -rnm``); further
                                      processes join it with ``nsenter``; sockets of this process can
                                      be opened inside it (``Namespace.call``); ``close()`` kills every
                                      process in it and checks that the namespace is gone
    Px4Sitl / ArduPilotSitl           start the autopilot in a namespace, in a fresh working folder,
                                      at a speed-up; its stdout, ulog / logs/ folder stay in the run
                                      folder, reachable from outside
    ArduPilotPersonality              fc-sim's ArduPilot personality (--config sim_ardupilot) behind
                                      ArduPilotSitl's interface: no build, no namespace, free ports
                                      (the SITL tests' ``ardupilot_personality`` rows, run in CI)
    GcsWatcher                        a ground station on the GCS port: records HEARTBEAT mode/armed
                                      changes and STATUSTEXT with the autopilot's time_boot_ms, can
                                      switch the mode like a GCS
    PtyPair / open_pty_pair()         a pseudo-terminal pair for ``--serial0 uart:/dev/pts/N:BAUD``
    achieved_ratio(...)               autopilot clock over wall clock from time_boot_ms samples

Why a holder process: PX4 keeps fixed files in /tmp (``/tmp/px4-sock-0``, ``/tmp/px4_lock-0``) and
every instance uses the same UDP ports; ArduPilot also opens TCP ports on all addresses. One network
namespace and one /tmp per run lets several flights run at once and keeps everything on a loopback
no other process can reach. Folders under the host's /tmp that a run needs (pytest's tmp_path) are
bind-mounted back at the same path inside, so paths are the same inside and outside.

Modules (their public names are importable from ``fc_testbed.sitl`` itself):

    load        the machine's load policy: cpu_pressure(), machine_busy(), load_speedup()
    builds      finding the builds: find_px4(), find_ardupilot(), default_sitl_home(),
                ardupilot_files(), the layouts accepted
    namespace   Namespace, namespaces_available(), the holder process, mounts, loopback up
    mavlink     the autopilots' ports, PREARM_BIT, param_value_decoded(), newest_boot_ms()
    watcher     GcsWatcher and its Event
    launchers   Px4Sitl, ArduPilotSitl and their common base, ArduPilotPersonality
    pty         PtyPair, open_pty_pair()
    probes      ClockSamples, achieved_ratio(), StreamProbe, flowing_rates()
    cli         the probes of ``python -m fc_testbed.sitl`` and the holder's entry (``holder``)

Run ``python -m fc_testbed.sitl --help`` for the probes used to measure the facts in docs/sitl.md.
"""
from __future__ import annotations

import os

# every public name of the package, importable from here (``__all__`` lists the core of them)
from fc_testbed.sitl.builds import ARDUPILOT_LAYOUTS, ENV_ARDUPILOT, ENV_PX4, PX4_LAYOUTS, PX4_NEEDS, ardupilot_files, default_sitl_home, find_ardupilot, find_px4  # noqa: F401
from fc_testbed.sitl.cli import main  # noqa: F401
from fc_testbed.sitl.launchers import ArduPilotPersonality, ArduPilotSitl, Px4Sitl
from fc_testbed.sitl.load import BUSY_CPU_PRESSURE_10S, BUSY_CPU_PRESSURE_60S, cpu_pressure, load_speedup, machine_busy  # noqa: F401
from fc_testbed.sitl.mavlink import ARDUPILOT_API_PORT, ARDUPILOT_GCS_PORT, PREARM_BIT, PX4_API_PORT, PX4_GCS_PORT, newest_boot_ms, param_value_decoded  # noqa: F401
from fc_testbed.sitl.namespace import CLONE_NEWNET, Namespace, NamespaceError, namespaces_available  # noqa: F401
from fc_testbed.sitl.probes import ClockSamples, StreamProbe, achieved_ratio, flowing_rates  # noqa: F401
from fc_testbed.sitl.pty import PtyPair, open_pty_pair
from fc_testbed.sitl.watcher import Event, GcsWatcher  # noqa: F401

os.environ.setdefault("MAVLINK20", "1")

__all__ = ["ENV_PX4", "ENV_ARDUPILOT", "find_px4", "find_ardupilot", "default_sitl_home", "ardupilot_files", "Namespace", "NamespaceError", "Px4Sitl",
           "ArduPilotSitl", "ArduPilotPersonality", "GcsWatcher", "PtyPair", "open_pty_pair", "achieved_ratio", "PX4_API_PORT",
           "PX4_GCS_PORT", "ARDUPILOT_GCS_PORT", "ARDUPILOT_API_PORT",
           "param_value_decoded", "ClockSamples", "StreamProbe", "namespaces_available"]
