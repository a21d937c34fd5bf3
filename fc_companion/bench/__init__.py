"""``fc-companion bench``: benchmarks, not tests. Each module measures one thing and reports
:class:`report.Figure` rows (value, unit, target, met) printed ✓/✗ and written to JSON:

    inprocess   the paper scenario in-process, the controller's update, the MPC, the fuzzy lookup
    records     what the records' write-through flush after every control tick costs (on vs off)
    udp         the real processes over UDP (lockstep throughput, latency, the sim alone)
    campaign    what the campaign engines cost (local pool, Ray)
    latency     the latency-compensated flights through fc-linkem (fc_testbed.latency_flight)
    sitl        flight quality on real PX4 / ArduPilot SITL builds (fc_testbed.sitl_flight)
    report      the Figure shape, its formatting and JSON

The flights of ``latency`` and ``sitl`` are the testbed's (``fc_testbed``, installed with the
package), the same flights the tests fly."""
