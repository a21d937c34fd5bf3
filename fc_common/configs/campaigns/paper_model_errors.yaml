# fc-companion campaign configs/campaigns/paper_model_errors.yaml [--workers N] [--out DIR]
# An EVALUATION campaign (with paper_gusts and rigid_body_envelope) of the improved variant against
# the faithful MPFISMC-BL, fixed k_max, the tuned PID and the SE(3) controller: the paper's §4
# scenario (configs/paper.yaml) with paper_gusts' randomised steps (per-step amplitude x U(-2, 2),
# switch-on time shifted by U(-4, +5) s) and what the paper's model does not have: sensor noise on
# the state fed to the controller, a transport delay of the state and of the command each way, and
# mass / hover-thrust model errors with a collective-thrust limit. Its own campaign seed: other draws
# than paper_gusts' and than the tuning campaign's (configs/campaigns/tuning_variant.yaml).
name: paper_model_errors
scenarios: [paper]
controllers: [mpfismc_bl, mpfismc_bl_plus, ismc_bl_kmax, pid_cascade, se3_geometric, ismc_bl_plus_kmax]   # the first: reference
seeds: 50
seed: 31
diverged_error_m: 1.0
settle_window_s: 5.0
max_error_after_s: 5.0
perturbations:
  gust_amplitude_scale: {dist: uniform, lo: -2.0, hi: 2.0, per_event: true}
  gust_time_shift_s: {dist: uniform, lo: -4.0, hi: 5.0, per_event: true}
  mass_error_frac: {dist: truncnormal, mean: 0.0, std: 0.1, lo: -0.25, hi: 0.25}
  hover_thrust_error_frac: {dist: normal, mean: 0.0, std: 0.03}
  thrust_limit_n: {dist: uniform, lo: 11.0, hi: 16.0}
  pos_noise_m: {dist: uniform, lo: 0.0, hi: 0.02}
  vel_noise_m_s: {dist: uniform, lo: 0.0, hi: 0.05}
  att_noise_rad: {dist: uniform, lo: 0.0, hi: 0.005}
  rate_noise_rad_s: {dist: uniform, lo: 0.0, hi: 0.02}
  link_delay_ms: {dist: choice, values: [0, 5, 10, 20]}
