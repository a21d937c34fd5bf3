# fc-companion campaign configs/campaigns/paper_gusts.yaml [--engine local|ray] [--workers N] [--out DIR]
# The paper's §4 scenario (configs/paper.yaml: reference, initial offset, the six persistent
# force/torque steps) over 100 seeds with randomised gusts: every step gets its own amplitude
# (× U(-2, 2): sign and size, up to twice the paper's 1 N / 1 rad/s^2) and its own switch-on time
# (shifted by U(-4, +5) s from the paper's 5, 10, ..., 30 s). Every controller meets the same 100 draws.
# mpfismc_bl_plus: the improved variant (control/baselines.py); se3_geometric: the SE(3) comparator
# (docs/comparators.md). An evaluation campaign of the variant: its search never sees these draws
# (configs/campaigns/tuning_variant.yaml).
name: paper_gusts
scenarios: [paper]
controllers: [mpfismc_bl, mpfismc_bl_plus, ismc_bl_kmax, pid_cascade, se3_geometric, ismc_bl_plus_kmax]   # the first: reference of the paired comparisons
seeds: 100
seed: 11
diverged_error_m: 1.0          # a flight ending with > 1 m position error over its last 5 s is "diverged"
settle_window_s: 5.0
max_error_after_s: 5.0         # max_error_m ignores the §4 start offset (0.5 m, 0.5 rad) of the first 5 s
perturbations:
  gust_amplitude_scale: {dist: uniform, lo: -2.0, hi: 2.0, per_event: true}
  gust_time_shift_s: {dist: uniform, lo: -4.0, hi: 5.0, per_event: true}
