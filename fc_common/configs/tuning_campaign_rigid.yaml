# Tuning scenario of the improved variant's search (configs/campaigns/tuning_variant.yaml,
# tools/tune_variant.py): configs/tuning.yaml's rigid body (motor lag and saturation, drag, light
# Dryden turbulence), waypoint trajectory and gust times, with the tuned PID's gains so that the
# comparators are the same as in the evaluation campaigns. Never an evaluation scenario.
name: tuning_rigid
control_rate_hz: 100
comparison_window_s: [0, 30]
controllers: [mpfismc_bl_plus, mpfismc_bl, ismc_bl_kmax, pid_cascade, se3_geometric]
variants: []
initial:
  pos_m: [0.0, 0.0, 1.0]
  euler_rad: [0.0, 0.0, 0.0]
trajectory:
  kind: waypoints
  duration_s: 30.0
  waypoints:
    speed_m_s: 0.6
    min_segment_s: 2.0
    points:
      - {pos_m: [1.0, 0.0, 1.0], dwell_s: 1.0}
      - {pos_m: [1.0, 1.0, 1.5], dwell_s: 1.0}
      - {pos_m: [0.0, 1.0, 1.5], dwell_s: 1.0}
      - {pos_m: [0.0, 0.0, 1.0], dwell_s: 1.0}
      - {pos_m: [0.5, -0.5, 0.7], dwell_s: 2.0}
plant:
  model: rigid_body
  rate_hz: 1000
disturbances:
  seed: 7
  dryden: {enabled: true, intensity: light, altitude_m: 10.0, airspeed_m_s: 3.0}
  steps:
    - {axis: y, value: 1.0, start_s: 3.0, unit: N}
    - {axis: q, value: 1.0, start_s: 7.0, unit: rad/s2}
    - {axis: x, value: -1.0, start_s: 11.0, unit: N}
    - {axis: r, value: 1.0, start_s: 14.0, unit: rad/s2}
    - {axis: z, value: -1.0, start_s: 18.0, unit: N}
    - {axis: p, value: -1.0, start_s: 22.0, unit: rad/s2}
controller:
  pid:                          # the tuned gains of configs/paper.yaml (tools/tune_pid.py)
    pos_p: [1.9, 1.9, 2.0]
    vel_p: [3.6, 3.6, 8.0]
    vel_i: [1.6, 1.6, 8.0]
    vel_d: [0.4, 0.4, 0.0]
    att_p: [13.0, 13.0, 5.6]
  indi:
    actuator_tau_s: 0.03
    axes: body
