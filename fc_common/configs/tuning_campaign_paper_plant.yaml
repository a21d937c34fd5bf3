# Tuning scenario of the improved variant's search (configs/campaigns/tuning_variant.yaml,
# tools/tune_variant.py): the paper's plant (eq. 5 + eq. 8) and vehicle with persistent force/torque
# steps like §4's, but another reference (a climbing helix instead of §4's), another start offset
# (0.35 m and -0.3 rad roll off the reference, the other way round from §4's) and other step times
# and order. Never an evaluation scenario: the nominal paper scenario and paper_gusts' draws are not
# seen by the search.
name: tuning_paper_plant
control_rate_hz: 100
comparison_window_s: [0, 35]
controllers: [mpfismc_bl_plus, mpfismc_bl, ismc_bl_kmax, pid_cascade, se3_geometric]
variants: []
initial:
  pos_m: [0.3, -0.3, 0.8]
  euler_rad: [-0.3, 0.0, 0.0]
trajectory:
  kind: helix
  duration_s: 35.0
  helix:
    center_m: [0.0, 0.0, 1.0]
    radius_m: 0.6
    angular_rate_rad_s: 0.35
    climb_rate_m_s: 0.03
plant:
  model: paper
  rate_hz: 1000
  vehicle:
    mass_kg: 0.74
    gravity_m_s2: 9.81
    arm_length_m: 0.21
    inertia_kg_m2: [0.004, 0.004, 0.0084]
    thrust_coeff_n_s2: 2.9842e-5
    drag_coeff_n_m_s2: 3.2320e-7
disturbances:
  steps:
    - {axis: z, value: -1.0, start_s: 4.0, unit: N}
    - {axis: q, value: -1.0, start_s: 8.0, unit: rad/s2}
    - {axis: x, value: 1.0, start_s: 12.0, unit: N}
    - {axis: r, value: -1.0, start_s: 16.0, unit: rad/s2}
    - {axis: y, value: -1.0, start_s: 20.0, unit: N}
    - {axis: p, value: 1.0, start_s: 24.0, unit: rad/s2}
controller:
  pid:                          # the tuned gains of configs/paper.yaml (tools/tune_pid.py)
    pos_p: [1.9, 1.9, 2.0]
    vel_p: [3.6, 3.6, 8.0]
    vel_i: [1.6, 1.6, 8.0]
    vel_d: [0.4, 0.4, 0.0]
    att_p: [13.0, 13.0, 5.6]
  indi:
    actuator_tau_s: 0.0
    axes: euler
