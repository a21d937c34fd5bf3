# An airframe-and-wind envelope on the realistic scenario (configs/rigid_body_dryden.yaml: rigid body
# with motor lag and saturation, Dryden turbulence, steady wind, two 1-cosine gusts), every perturbation
# the spec knows drawn at once: the controller's model errors, the motors, the wind, sensor noise and a
# transport delay of the state and of the command. An evaluation campaign of the improved variant
# mpfismc_bl_plus (its search never sees these draws: configs/campaigns/tuning_variant.yaml).
name: rigid_body_envelope
scenarios: [rigid_body_dryden]
controllers: [mpfismc_bl, mpfismc_bl_plus, ismc_bl_kmax, pid_cascade, se3_geometric, ismc_bl_plus_kmax]
seeds: 50
perturbations:
  mass_error_frac: {dist: truncnormal, mean: 0.0, std: 0.1, lo: -0.25, hi: 0.25}
  inertia_error_frac: {dist: uniform, lo: -0.3, hi: 0.3}
  motor_time_constant_s: {dist: uniform, lo: 0.015, hi: 0.06}
  thrust_limit_n: {dist: uniform, lo: 11.0, hi: 16.0}
  hover_thrust_error_frac: {dist: normal, mean: 0.0, std: 0.03}
  gust_amplitude_scale: {dist: uniform, lo: 0.5, hi: 2.0, per_event: true}
  gust_time_shift_s: {dist: uniform, lo: -5.0, hi: 5.0}
  dryden_sigma_m_s: {dist: uniform, lo: 0.5, hi: 3.0}
  mean_wind_m_s: {dist: uniform, lo: 0.0, hi: 5.0}
  mean_wind_dir_rad: {dist: uniform, lo: -3.14159, hi: 3.14159}
  pos_noise_m: {dist: uniform, lo: 0.0, hi: 0.02}
  vel_noise_m_s: {dist: uniform, lo: 0.0, hi: 0.05}
  att_noise_rad: {dist: uniform, lo: 0.0, hi: 0.005}
  rate_noise_rad_s: {dist: uniform, lo: 0.0, hi: 0.02}
  link_delay_ms: {dist: choice, values: [0, 5, 10, 20]}
