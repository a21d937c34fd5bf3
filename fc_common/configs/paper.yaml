# The paper's §4 experiment, flown in-process by `fc-companion repro` (PAPER_NOTES.md).
# Every key is validated: an unknown key or an out-of-range value stops with exit status 2.
name: paper
control_rate_hz: 100            # controller period 10 ms, zero-order hold on the plant
comparison_window_s: [0, 40]    # the paper's U figure fits 0-40 s: the paper-comparable window
controllers: [mpfismc_bl, mpfismc_bl_plus, mpfismc_bl_effort, ismc_bl_kmin, ismc_bl_kmax, pid_cascade, pid_px4_defaults,
              mpc_hinf, backstepping, se3_geometric, se3_geometric_lee_gains, indi]   # the comparators: docs/comparators.md
variants: [yaw_offset]          # also fly §4 read literally: psi(0) = 0.5 rad instead of phi(0)

initial:                        # §4: [x y z] = [0 0.5 0.5] m, one angle at 0.5 rad (roll, PAPER_NOTES)
  pos_m: [0.0, 0.5, 0.5]
  vel_m_s: [0.0, 0.0, 0.0]
  euler_rad: [0.5, 0.0, 0.0]
  body_rate_rad_s: [0.0, 0.0, 0.0]

trajectory:
  kind: paper
  duration_s: 50.0

plant:
  model: paper                  # eq. 5 (full rotation terms) + eq. 8
  rate_hz: 1000                 # RK4 at 1 kHz
  vehicle:
    mass_kg: 0.74
    gravity_m_s2: 9.81
    arm_length_m: 0.21
    inertia_kg_m2: [0.004, 0.004, 0.0084]
    thrust_coeff_n_s2: 2.9842e-5
    drag_coeff_n_m_s2: 3.2320e-7

disturbances:                   # §4: persistent steps, switched on and left on
  steps:
    - {axis: x, value: 1.0, start_s: 5.0, unit: N}
    - {axis: p, value: 1.0, start_s: 10.0, unit: rad/s2}   # eq. 15 B = I: 1 rad/s^2 (PAPER_NOTES)
    - {axis: y, value: 1.0, start_s: 15.0, unit: N}
    - {axis: q, value: 1.0, start_s: 20.0, unit: rad/s2}
    - {axis: z, value: 1.0, start_s: 25.0, unit: N}
    - {axis: r, value: 1.0, start_s: 30.0, unit: rad/s2}

controller:
  kind: mpfismc_bl
  mass_kg: 0.74
  gravity_m_s2: 9.81
  inertia_kg_m2: [0.004, 0.004, 0.0084]
  sliding:
    lam:   {x: 1.0, y: 1.0, z: 1.6, phi: 1.0, theta: 1.0, psi: 1.0}   # §4 (phi, theta: fuzzy)
    k_i:   {x: 1.0, y: 1.0, z: 2.0, phi: 1.0, theta: 1.0, psi: 0.14}  # §4
    beta:  {x: 1.0, y: 1.0, z: 1.0, phi: 1.0, theta: 1.0, psi: 1.0}   # §4: boundary layers 1
  limits:
    thrust_min_n: 0.5
    thrust_max_n: 14.5
    tilt_max_rad: 0.6
  command_filter:
    omega_rad_s: 40.0
    zeta: 1.0
    feedforward: average
  mpc:                          # Table 2
    enabled: true
    variant: faithful
    sample_time_s: 0.1
    horizon: 10
    control_horizon: 2
    gamma: {x: 1.0, y: 1.0, z: 1.0, phi: 1.0, theta: 1.0, psi: 1.0}   # k_min = gamma + eta = 1
    eta:   {x: 0.0, y: 0.0, z: 0.0, phi: 0.0, theta: 0.0, psi: 0.0}
    k_max: {x: 15.0, y: 15.0, z: 15.0, phi: 10.0, theta: 10.0, psi: 15.0}
    mu_s: 1.0                   # not given by the paper (PAPER_NOTES defaults)
    mu_k: 0.1
    mu_effort: 0.002            # used by the "effort" variant only (a milder tracking-for-effort trade)
  pid:                          # pid_cascade: PX4 defaults scaled by tools/tune_pid.py (s_pos 2, s_att 2):
    pos_p: [1.9, 1.9, 2.0]      # equal effort with MPFISMC-BL on configs/tuning.yaml (rigid body, Dryden,
    vel_p: [3.6, 3.6, 8.0]      # another trajectory and gust times); never tuned on this scenario
    vel_i: [1.6, 1.6, 8.0]
    vel_d: [0.4, 0.4, 0.0]
    att_p: [13.0, 13.0, 5.6]
  plus:                         # the improved variant mpfismc_bl_plus (paper fidelity: improved-variant): tools/tune_variant.py's
    pos_scale: 3.25             # search on configs/campaigns/tuning_variant.yaml (never this scenario): translational lambda x3.25, k_I x10.6
    att_scale: 4.0              # rotational lambda (fuzzy outputs, lambda_psi) x4, k_I x16
    beta_scale: 4.0             # boundary layers x4
    mpc_variant: faithful       # eq. 29-35's prediction (sigma frozen over the horizon)
    mu_effort: 0.0
    mu_k: 0.1
    gain_hold: ramp             # new gains reached over T_s
    integral_start: zero        # eq. 17-21's integrals from 0
    dhat_feedforward: {x: 0.0, y: 0.0, z: 0.0, phi: 0.0, theta: 0.0, psi: 0.0}   # no d-hat fed forward (eq. 26-28)
    torque_link_delay_s: 0.01   # the state predicted over an assumed 10 ms round trip (eq. 8 integrated)
    z_slope_scale: 0.625        # z's lambda x0.625 and k_I x0.39 more (z's surface x2.03, softer than x and y's)
    z_integral_scale: 0.35      # z's k_I x0.35 more (x1.44 of sec. 4's in all): the thrust's answer to a vertical step
  # The comparators (docs/comparators.md): tools/tune_comparators.py's grid on configs/tuning.yaml (the PID's
  # procedure, never this scenario; tools/data/tune_comparators.txt), the same values as the config defaults.
  mpc_hinf:                     # the paper's "MPC + NL H-inf [75]" structure, reconstructed (Raffo et al. 2010)
    sample_time_s: 0.01         # MPC every control tick, every move free over N = 20, the DARE as terminal cost
    horizon: 20
    q_int: [11.390625, 11.390625, 11.390625]   # MPC weights on (int e, e, de), x, y, z
    q_pos: [50.625, 50.625, 50.625]
    q_vel: [2.25, 2.25, 2.25]
    r_acc: [0.1, 0.1, 0.1]
    w_int: [4.21875, 4.21875, 4.21875]         # H-inf weights omega_3, omega_2, omega_1 of (int e, e, de), roll, pitch, yaw
    w_pos: [5.625, 5.625, 5.625]
    w_vel: [0.75, 0.75, 0.75]
    w_u: [0.1, 0.1, 0.1]
    gamma: [1.0, 1.0, 1.0]                     # the L2-gain bound from the disturbance acceleration to z
  backstepping:                 # the paper's "Back Stepping [75]" column, reconstructed (Bouabdallah and Siegwart 2007)
    c1:  {x: 2.25, y: 2.25, z: 3.0, phi: 8.0, theta: 8.0, psi: 4.0}
    c2:  {x: 4.5, y: 4.5, z: 6.0, phi: 16.0, theta: 16.0, psi: 8.0}
    lam: {x: 1.125, y: 1.125, z: 2.25, phi: 4.0, theta: 4.0, psi: 1.0}
  se3:                          # Lee, Leok, McClamroch 2010; gains per unit mass / inertia (Lee's x 1.5 position, x 0.75 attitude)
    k_pos_1_s2: [36.0, 36.0, 36.0]
    k_vel_1_s: [8.4, 8.4, 8.4]
    k_att_1_s2: [60.4345, 58.6464, 35.9886]
    k_rate_1_s: [23.2317, 22.5444, 13.8344]
  indi:                         # Smeur, Chu, de Croon 2016 (+ the cascaded position INDI of 2018)
    k_pos_1_s: [2.0, 2.0, 2.0]
    k_vel_1_s: [10.0, 10.0, 10.0]
    k_att_1_s: [12.0, 12.0, 6.0]
    k_rate_1_s: [37.5, 37.5, 15.0]
    filter_omega_rad_s: 3.5
    actuator_tau_s: 0.0         # eq. 8 takes the torque as it is: no actuator lag on this plant
    axes: euler                 # eq. 8: Euler-angle accelerations, effectiveness 1/J there (B = I)
  fuzzy:                        # Table 1; Fig. 4's shapes are not given numerically
    enabled: true
    error_max_rad: 0.2
    lambda_small: 1.0
    lambda_large: 3.0
    output_halfwidth: 1.0
