"""Performance indices of Tables 3–4 and loop-timing statistics (pure, numpy).

* ``ise``       = ∫ e² dt (SI units, trapezoidal rule over the samples);
* ``ise_paper`` = Σ e_k² over samples every 10 ms — the paper's magnitudes fit this, not ∫e² dt
  (PAPER_NOTES, "Metrics");
* ``iadu``      = Σ |u_k − u_{k−1}| (total variation) at the control rate.
"""
from __future__ import annotations

import numpy as np

from ..datatypes import CHANNELS

PAPER_SAMPLE_S = 0.01

STATES = CHANNELS                    # the tracked states: the six channels, in their order
SIGNALS = ("U", "tau_phi", "tau_theta", "tau_psi")

# Tables 3 and 4 of the paper (its own column and the two columns it copies from its reference [9]).
PAPER_TABLES = {
    "ise_paper": {
        "mpfismc_bl": {"x": 14.8820, "y": 13.7215, "z": 10.6038, "phi": 13.1810, "theta": 3.7235, "psi": 2.1226},
        "mpc_nl_hinf": {"x": 18.2883, "y": 16.4420, "z": 11.2947, "phi": 4.6388, "theta": 4.7846, "psi": 4.6225},
        "backstepping": {"x": 26.1467, "y": 22.0603, "z": 19.0209, "phi": 19.4346, "theta": 8.0633, "psi": 5.2219},
    },
    "iadu": {
        "mpfismc_bl": {"U": 17.2867, "tau_phi": 61.8308, "tau_theta": 64.8345, "tau_psi": 8.7451},
        "mpc_nl_hinf": {"U": 17.6692, "tau_phi": 63.9550, "tau_theta": 65.4172, "tau_psi": 18.7141},
        "backstepping": {"U": 20.8502, "tau_phi": 199.9717, "tau_theta": 220.3820, "tau_psi": 43.1515},
    },
}


def ise(t_s: np.ndarray, e: np.ndarray) -> float:
    """∫ e² dt by the trapezoidal rule."""
    t_s = np.asarray(t_s, float)
    e2 = np.asarray(e, float) ** 2
    if t_s.size < 2:
        return 0.0
    return float(np.sum(0.5 * (e2[1:] + e2[:-1]) * np.diff(t_s)))


def ise_paper(t_s: np.ndarray, e: np.ndarray, sample_s: float = PAPER_SAMPLE_S) -> float:
    """Σ e_k² over the samples that fall on the paper's 10 ms grid (all of them at 100 Hz)."""
    t_s = np.asarray(t_s, float)
    e = np.asarray(e, float)
    if t_s.size == 0:
        return 0.0
    period = np.median(np.diff(t_s)) if t_s.size > 1 else sample_s
    if period >= sample_s * 0.999:
        return float(np.sum(e ** 2))
    step = max(1, int(round(sample_s / period)))
    return float(np.sum(e[::step] ** 2))


def iadu(u: np.ndarray) -> float:
    """Σ |u_k − u_{k−1}|."""
    u = np.asarray(u, float)
    return float(np.sum(np.abs(np.diff(u)))) if u.size > 1 else 0.0


def window_mask(t_s: np.ndarray, t0: float, t1: float) -> np.ndarray:
    t_s = np.asarray(t_s, float)
    return (t_s >= t0 - 1e-9) & (t_s <= t1 + 1e-9)


def tracking_indices(t_s: np.ndarray, errors: dict[str, np.ndarray], signals: dict[str, np.ndarray],
                     t0: float = 0.0, t1: float = float("inf")) -> dict[str, dict[str, float]]:
    """ISE, paper-sampled ISE and IADU over the window [t0, t1]."""
    m = window_mask(t_s, t0, t1)
    tw = np.asarray(t_s)[m]
    return {
        "ise": {k: ise(tw, np.asarray(v)[m]) for k, v in errors.items()},
        "ise_paper": {k: ise_paper(tw, np.asarray(v)[m]) for k, v in errors.items()},
        "iadu": {k: iadu(np.asarray(v)[m]) for k, v in signals.items()},
    }


def timing_stats(values: np.ndarray | list[float]) -> dict[str, float]:
    """median, p90, p99, max, mean and count of a sample (e.g. microseconds)."""
    v = np.asarray(values, float)
    if v.size == 0:
        return {"count": 0, "median": float("nan"), "p90": float("nan"), "p99": float("nan"),
                "max": float("nan"), "mean": float("nan")}
    return {"count": int(v.size), "median": float(np.median(v)), "p90": float(np.percentile(v, 90)),
            "p99": float(np.percentile(v, 99)), "max": float(v.max()), "mean": float(v.mean())}
