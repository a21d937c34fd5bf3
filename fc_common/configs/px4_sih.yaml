# fc-companion run on PX4 SITL with SIH (a build of PX4 main 752ecd3d1b, airframe
# 10040_sihsim_quadx). The SITL mission of the tests and `fc-companion bench --sitl`: ground start →
# take-off (PX4's own, MIS_TAKEOFF_ALT) → OFFBOARD → a smooth transit to (0, 0, 2) → hover 25 s
# (5 s settling + the 20 s measured) → the 4 m square at 1 m/s (velocity stepping at the corners)
# → land → disarm.
# Airframe (sitl/README.md, SIH_* parameters): mass 1.0 kg, inertia 0.025/0.025/0.030 kg·m²,
# 5 N per rotor (20 N total), MPC_THR_HOVER 0.5, MPC_TILTMAX_AIR 45°.
profile_name: px4
link:
  connect: udpin:127.0.0.1:14540       # PX4 SITL API (onboard) port
  source_system: 1
  source_component: 191
  state_source: auto                   # ODOMETRY (PX4 streams it on the onboard link)
  heartbeat_timeout_s: 3.0
loop:
  rate_hz: 50                          # of PX4's clock; × the SITL speed-up in wall time
  clock: autopilot
output:
  rate_bandwidth_params: []          # PX4's MC_*RATE_P are normalised gains: the model's rate loop instead
  mode: attitude
  hover_thrust: 0.5
  hover_thrust_param: MPC_THR_HOVER
profile:
  autopilot: px4
  allowed_outputs: [attitude, rates, position]
mission:
  on_ground: takeoff
  on_airborne: refuse               # a restart never takes over an airborne vehicle (exit 3)
  ready_hold_s: 3.0                  # PX4 SIH's GPS flickers in its first seconds on a loaded machine
  takeoff_by: autopilot
  takeoff_alt_m: 2.0
  takeoff_timeout_s: 40.0
  start_from: engaged
  transit_speed_m_s: 1.0
  on_complete: land
  land_timeout_s: 90.0
failsafe:
  stale_state_s: 0.5                   # autopilot time: 100 ms of wall at a 5x SITL speed-up
  stale_grace_s: 1.0
  action: hold
  after_link_loss: hold
  on_signal: hold
envelope:
  max_position_error_m: 3.0
  max_distance_m: 20.0
  max_altitude_m: 10.0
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
  mass_kg: 1.0
  inertia_kg_m2: [0.025, 0.025, 0.030]
  limits:
    thrust_max_n: 20.0
    tilt_max_rad: 0.5
  # PX4 SIH's attitude loop as the outer loop sees it, identified in flight (tools/identify_sitl.py px4:
  # cold boot at PX4_SIM_SPEED_FACTOR 5, fc-companion identify, +-0.1 rad roll/pitch doublets of 0.8 s,
  # 4 per axis, on the commands' issue times and the attitude's own stamps); roll/pitch the mean of
  # three runs (roll tau 0.151/0.151/0.143 s, delay 0.094/0.103/0.103 s; pitch 0.149/0.147/0.145,
  # 0.093/0.104/0.103). PX4's own parameters give tau 0.155, delay 0.092 (tools/inner_loop_figures.py px4).
  # Yaw (PX4's slow yaw loop is no first order: r2 0.86 in flight), the rate loop (1/(MC_ROLLRATE_K *
  # MC_ROLLRATE_P * torque authority)) and the thrust lag (SIH_T_TAU) from the parameters; tilt limit
  # MPC_TILTMAX_AIR 45 deg (read from the build).
  inner_loop:
    enabled: true
    source: "PX4 SIH identified in flight 2026-12-17 (tools/identify_sitl.py, 3 runs); yaw, rate loop, thrust from its parameters"
    tau_s: [0.148, 0.147, 0.214]
    delay_s: [0.100, 0.100, 0.301]
    rate_tau_s: [0.0589, 0.0589, 0.375]
    thrust_tau_s: 0.05
    thrust_delay_s: 0.0
    tilt_max_rad: 0.7854
  design:
    rule: separation        # the outer loop chosen from inner_loop (control/inner_loop/; docs/controller.md#the-outer-loop-on-an-autopilot)
    predict: true           # attitude mode: flown on the state predicted over the inner loop's and the link's delay
