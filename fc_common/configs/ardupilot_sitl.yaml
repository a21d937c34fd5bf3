# fc-companion run on ArduPilot Copter SITL (a build of master 90700977c5, Copter 4.7.0-dev,
# `--model +`) in GUIDED_NOGPS. The SITL mission of the tests and `fc-companion bench --sitl`: ground
# start → GUIDED_NOGPS → arm → idle through the spool-up → a smooth climb flown by the controller to
# 2 m → hover 25 s (5 s settling + the 20 s measured) → the 4 m square at 1 m/s (velocity stepping at
# the corners) → LAND → disarm.
# Airframe: ArduPilot's SITL frame model (libraries/SITL/SIM_Frame.h default_model: mass 3.0 kg,
# diagonal 0.35 m, hoverThrOut 0.39); hover thrust read from MOT_THST_HOVER.
profile_name: ardupilot
link:
  connect: udpin:127.0.0.1:14551       # --serial1 udpclient:127.0.0.1:14551 (the API link of the harness)
  source_system: 245                   # our own sysid: ArduPilot's GCS failsafe counts this one's heartbeats
  source_component: 191
  target_system: 0
  target_component: 1
  state_source: attitude_position      # ArduPilot sends ATTITUDE_QUATERNION + LOCAL_POSITION_NED
  heartbeat_timeout_s: 3.0
loop:
  rate_hz: 50
  clock: autopilot
output:
  mode: attitude
  hover_thrust: 0.36
  hover_thrust_param: MOT_THST_HOVER
profile:
  autopilot: ardupilot
  guided_mode: 20                      # GUIDED_NOGPS
  position_mode: 4                     # GUIDED (output.mode position: ArduPilot's own position controller)
  hold_mode: 2                         # ALT_HOLD
  land_mode: 9                         # LAND
  allow_thrust_option: true
  # the autopilot hands back on its own when the companion dies: its GCS failsafe counts our
  # heartbeats (MAV_GCS_SYSID = our sysid; SYSID_MYGCS before ArduPilot 4.7) and LANDs (FS_GCS_ENABLE
  # 5) FS_GCS_TIMEOUT (5 s) after the last one. Set and read back at start, put back at the end.
  set_params:
    - {name: MAV_GCS_SYSID, value: 245, alt_names: [SYSID_MYGCS]}
    - {name: FS_GCS_ENABLE, value: 5}
  allowed_outputs: [attitude, rates, position]
mission:
  on_ground: takeoff
  on_airborne: refuse               # a restart never takes over an airborne vehicle (exit 3)
  takeoff_by: controller               # in GUIDED_NOGPS the climb is ours
  takeoff_alt_m: 2.0
  takeoff_speed_m_s: 1.0
  climb_delay_s: 3.0                   # thrust has no effect for ~2.5 s after arming (spool-up)
  start_from: engaged
  pre_stream_s: 0.5
  engage_timeout_s: 5.0
  on_complete: land
  land_timeout_s: 90.0
failsafe:
  stale_state_s: 0.5                   # autopilot time: 100 ms of wall at a 5x SITL speed-up
  stale_grace_s: 1.0
  action: land
  after_link_loss: hold
  on_signal: land
envelope:
  max_position_error_m: 3.0
  max_distance_m: 20.0
  max_altitude_m: 10.0
  action: land
trajectory:
  kind: waypoints
  duration_s: 41.0                     # 25 s hover + 16 s square
  waypoints:
    timing: constant_speed
    speed_m_s: 1.0
    points:                            # paper frame: x north, y WEST, z up (east 4 m = y -4)
      - {pos_m: [0.0, 0.0, 2.0], dwell_s: 25.0}
      - {pos_m: [4.0, 0.0, 2.0]}
      - {pos_m: [4.0, -4.0, 2.0]}
      - {pos_m: [0.0, -4.0, 2.0]}
      - {pos_m: [0.0, 0.0, 2.0]}
controller:
  kind: mpfismc_bl
  mass_kg: 3.0
  inertia_kg_m2: [0.06, 0.06, 0.1]
  limits:
    thrust_max_n: 70.0
    tilt_max_rad: 0.5
  # ArduPilot Copter SITL's attitude loop in GUIDED_NOGPS as the outer loop sees it, identified in flight
  # (tools/identify_sitl.py ardupilot: cold boot at --speedup 5, fc-companion identify, +-0.1 rad
  # roll/pitch/yaw doublets of 0.8 s, 3-4 per axis, on the commands' issue times and the attitude's own
  # stamps); the mean of four runs (roll tau 0.150/0.153/0.147/0.150 s, delay 0.032/0.036/0.031/0.033 s;
  # pitch 0.149/0.146/0.149/0.148, 0.032/0.022/0.033/0.028; yaw 0.125/0.123/0.123, 0.278/0.276/0.286).
  # tau is ATC_INPUT_TC (0.15 s: ArduPilot's input shaping with ATC_RATE_FF_ENAB 1); the delay could not
  # be had from its parameters. Tilt limit ANGLE_MAX 3000 cdeg (read from the build). Rate loop (rates
  # mode): first order + delay of the body rates on the rate commands of a rates-mode mission flight
  # (closed loop, r2 0.6-0.9: tau 0.071/0.069/0.112 s, delay < 5 ms roll/pitch); ArduPilot's rate gains
  # are normalised against an airframe its parameters do not describe. Thrust lag: not identified
  # (0.05 s assumed).
  inner_loop:
    enabled: true
    source: "ArduPilot Copter SITL identified in flight 2026-12-17 (tools/identify_sitl.py, 4 runs; rate loop from a rates flight); thrust lag assumed"
    tau_s: [0.150, 0.148, 0.124]
    delay_s: [0.033, 0.029, 0.280]
    rate_tau_s: [0.071, 0.069, 0.112]
    thrust_tau_s: 0.05
    thrust_delay_s: 0.0
    tilt_max_rad: 0.5236
  design:
    rule: separation        # the outer loop chosen from inner_loop (control/inner_loop/; docs/controller.md#the-outer-loop-on-an-autopilot)
    predict: true           # attitude mode: flown on the state predicted over the inner loop's and the link's delay
