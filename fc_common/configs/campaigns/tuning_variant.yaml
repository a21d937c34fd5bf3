# fc-companion campaign configs/campaigns/tuning_variant.yaml [--workers N] [--out DIR]
# The TUNING campaign of the improved variant mpfismc_bl_plus (tools/tune_variant.py searches its
# structure options and gains on these draws only). Disjoint from the evaluation campaigns
# (paper_gusts, rigid_body_envelope, paper_model_errors): other scenarios (configs/tuning_campaign_*.yaml:
# the rigid body on configs/tuning.yaml's waypoints and gust times, and the paper's plant on a helix with
# another start offset and other step times), another campaign seed (other draws), and every perturbation
# the evaluation campaigns use drawn here too, from ranges of the same kind: per-step gust amplitudes
# and switch-on times, mass, inertia and hover-thrust model errors, a thrust limit, sensor noise (from
# none up to the envelope's) and a transport delay each way.
name: tuning_variant
scenarios: [../tuning_campaign_rigid.yaml, ../tuning_campaign_paper_plant.yaml]
controllers: [mpfismc_bl_plus, mpfismc_bl, ismc_bl_kmax, pid_cascade, se3_geometric]   # the first: reference
seeds: 20                      # per scenario: 40 draws
seed: 2027
diverged_error_m: 1.0
settle_window_s: 5.0
max_error_after_s: 5.0
perturbations:
  gust_amplitude_scale: {dist: uniform, lo: -2.0, hi: 2.0, per_event: true}
  gust_time_shift_s: {dist: uniform, lo: -2.5, hi: 3.0, per_event: true}
  mass_error_frac: {dist: truncnormal, mean: 0.0, std: 0.1, lo: -0.2, hi: 0.2}
  inertia_error_frac: {dist: uniform, lo: -0.2, hi: 0.2}
  hover_thrust_error_frac: {dist: uniform, lo: -0.05, hi: 0.05}
  thrust_limit_n: {dist: uniform, lo: 12.0, hi: 16.0}
  pos_noise_m: {dist: uniform, lo: 0.0, hi: 0.02}
  vel_noise_m_s: {dist: uniform, lo: 0.0, hi: 0.05}
  att_noise_rad: {dist: uniform, lo: 0.0, hi: 0.005}
  rate_noise_rad_s: {dist: uniform, lo: 0.0, hi: 0.02}
  link_delay_ms: {dist: choice, values: [0, 5, 10, 20]}
