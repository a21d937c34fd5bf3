"""Campaign specification: YAML → validated frozen dataclasses (``fc_common.schema``).

A spec names scenarios, controllers, the number of seeds and the perturbations with their
distributions (configs/campaigns/*.yaml). Every problem is a :class:`ConfigError` naming the file,
the dotted key and the allowed range (exit status 2), found before any flight is flown.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

from fc_common.schema import ConfigError, load_file, param

DISTRIBUTIONS = ("uniform", "normal", "truncnormal", "choice", "fixed")


@dataclass(frozen=True)
class Distribution:
    """One perturbation's distribution. uniform: lo, hi; normal: mean, std (mean ± 6 std must lie in
    the perturbation's range; the rare draw beyond it is redrawn); truncnormal: mean, std, lo, hi;
    choice: values (equally likely); fixed: value. ``per_event`` (gust keys only): one independent
    draw per disturbance event of the scenario instead of one for all."""

    dist: str = param(choices=DISTRIBUTIONS, doc="distribution family")
    lo: float | None = param(None, lo=-1e6, hi=1e6, doc="lower bound (uniform, truncnormal)")
    hi: float | None = param(None, lo=-1e6, hi=1e6, doc="upper bound (uniform, truncnormal)")
    mean: float | None = param(None, lo=-1e6, hi=1e6, doc="mean (normal, truncnormal)")
    std: float | None = param(None, lo=0.0, hi=1e6, lo_open=True, doc="standard deviation (normal, truncnormal)")
    values: tuple[float, ...] = param((), lo=-1e6, hi=1e6, doc="the choices (choice)")
    value: float | None = param(None, lo=-1e6, hi=1e6, doc="the value (fixed)")
    per_event: bool = param(False, doc="gust keys: one draw per disturbance event")

    def support(self) -> tuple[float, float]:
        """The smallest and largest value a draw can take."""
        if self.dist in ("uniform", "truncnormal"):
            return (self.lo, self.hi)
        if self.dist == "normal":
            return (self.mean - 6.0 * self.std, self.mean + 6.0 * self.std)
        if self.dist == "choice":
            return (min(self.values), max(self.values))
        return (self.value, self.value)


# name: (lo, hi, unit, available over UDP, per_event allowed, what it does)
PERTURBATIONS: dict[str, tuple[float, float, str, bool, bool, str]] = {
    "mass_error_frac": (-0.5, 1.0, "", True, False,
                        "true (plant) mass = model mass × (1 + e); the controller keeps its model"),
    "inertia_error_frac": (-0.5, 1.0, "", True, False,
                           "true inertia Jx, Jy, Jz = model × (1 + e); the controller keeps its model"),
    "motor_time_constant_s": (1e-4, 0.5, "s", True, False, "motor lag τ_m of the rigid-body plant"),
    "thrust_limit_n": (0.1, 1000.0, "N", True, False,
                       "highest collective thrust the vehicle makes (rigid body: ω_max of the motors; paper "
                       "model: the commanded collective clipped before the plant)"),
    "hover_thrust_error_frac": (-0.5, 0.5, "", False, False,
                                "the controller's hover-thrust estimate is (1 + e) × the true one: the "
                                "plant makes (1 + e) × the commanded collective thrust"),
    "gust_amplitude_scale": (-10.0, 10.0, "", True, True,
                             "every disturbance event's amplitude (steps, pulses: value; gusts: peak "
                             "velocity) × this"),
    "gust_time_shift_s": (-1e4, 1e4, "s", True, True, "every disturbance event's start time + this"),
    "dryden_sigma_m_s": (0.0, 20.0, "m/s", True, False,
                         "Dryden turbulence on, σ_u = σ_v = this, σ_w in MIL-F-8785C's ratio at the "
                         "scenario's reference altitude"),
    "mean_wind_m_s": (0.0, 50.0, "m/s", True, False, "steady horizontal wind speed (replaces the scenario's)"),
    "mean_wind_dir_rad": (-math.pi, math.pi, "rad", True, False,
                          "direction the steady wind blows towards, from +x (north) towards +y (west)"),
    "pos_noise_m": (0.0, 10.0, "m", False, False, "σ of white noise on the position fed to the controller"),
    "vel_noise_m_s": (0.0, 10.0, "m/s", False, False, "σ of white noise on the velocity fed to the controller"),
    "att_noise_rad": (0.0, 1.0, "rad", False, False, "σ of white noise on the Euler angles fed to the controller"),
    "rate_noise_rad_s": (0.0, 10.0, "rad/s", False, False, "σ of white noise on the body rates fed to the controller"),
    "link_delay_ms": (0.0, 1000.0, "ms", False, False,
                      "transport delay each way: of the state fed to the controller and of its command "
                      "(rounded to the plant step)"),
}


def _pfield(name: str):
    lo, hi, unit, udp, per_event, doc = PERTURBATIONS[name]
    unit_txt = f" {unit}" if unit else ""
    return param(None, doc=f"{doc} [{lo:g}, {hi:g}]{unit_txt}{'' if udp else ' (in-process only)'}")


@dataclass(frozen=True)
class Perturbations:
    """The perturbations drawn per seed (all optional; the same draw for every controller)."""

    mass_error_frac: Distribution | None = _pfield("mass_error_frac")
    inertia_error_frac: Distribution | None = _pfield("inertia_error_frac")
    motor_time_constant_s: Distribution | None = _pfield("motor_time_constant_s")
    thrust_limit_n: Distribution | None = _pfield("thrust_limit_n")
    hover_thrust_error_frac: Distribution | None = _pfield("hover_thrust_error_frac")
    gust_amplitude_scale: Distribution | None = _pfield("gust_amplitude_scale")
    gust_time_shift_s: Distribution | None = _pfield("gust_time_shift_s")
    dryden_sigma_m_s: Distribution | None = _pfield("dryden_sigma_m_s")
    mean_wind_m_s: Distribution | None = _pfield("mean_wind_m_s")
    mean_wind_dir_rad: Distribution | None = _pfield("mean_wind_dir_rad")
    pos_noise_m: Distribution | None = _pfield("pos_noise_m")
    vel_noise_m_s: Distribution | None = _pfield("vel_noise_m_s")
    att_noise_rad: Distribution | None = _pfield("att_noise_rad")
    rate_noise_rad_s: Distribution | None = _pfield("rate_noise_rad_s")
    link_delay_ms: Distribution | None = _pfield("link_delay_ms")

    def active(self) -> dict[str, Distribution]:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if getattr(self, f.name) is not None}


@dataclass(frozen=True)
class UdpOptions:
    """``over: udp``: each run is a bundled-sim + daemon pair in lockstep on its own free ports."""

    mode: str = param("torque", choices=("torque", "attitude", "rates"), doc="the daemon's output mode")
    timeout_s: float = param(300.0, lo=5.0, hi=1e5, unit="s", doc="wall-time limit of one pair")


@dataclass(frozen=True)
class CampaignSpec:
    name: str = param("campaign", doc="label of the campaign in reports")
    scenarios: tuple[str, ...] = param(("paper",), length=(1, 100),
                                       doc="bundled scenario names ('paper', 'rigid_body_dryden') or config paths "
                                           "(relative to the spec file)")
    controllers: tuple[str, ...] = param(("mpfismc_bl",), length=(1, 100),
                                         doc="registered controller names (control/baselines.py); the first is "
                                             "the reference of the paired comparisons")
    seeds: int = param(10, lo=1, hi=1_000_000, doc="number of seeds (draws) per scenario")
    seed: int = param(0, lo=0, hi=2**63 - 1, doc="campaign seed: draws are keyed by it, the scenario and the seed index")
    over: str = param("inprocess", choices=("inprocess", "udp"),
                      doc="inprocess: the plant in the run function; udp: fc-sim + fc-companion run in lockstep")
    duration_s: float | None = param(None, lo=0.1, hi=1e5, unit="s", doc="flight duration (default: the scenario's)")
    comparison_window_s: tuple[float, ...] | None = param(None, lo=0.0, hi=1e5, length=2, unit="s",
                                                          doc="window of the indices (default: the scenario's)")
    diverged_error_m: float = param(1.0, lo=0.001, hi=1e4, unit="m",
                                    doc="a flight that ends with a position error above this over the settle "
                                        "window is 'diverged'")
    settle_window_s: float = param(5.0, lo=0.0, hi=1e5, unit="s", doc="the last seconds the diverged test looks at")
    max_error_after_s: float = param(5.0, lo=0.0, hi=1e5, unit="s",
                                     doc="max_error_m looks at t >= this (the scenario's start offset excluded; "
                                         "whole run if the flight is shorter)")
    run_timeout_s: float = param(300.0, lo=0.01, hi=1e5, unit="s", doc="wall-time limit of one in-process run")
    perturbations: Perturbations = param(default_factory=Perturbations)
    udp: UdpOptions = param(default_factory=UdpOptions)


# ---------------------------------------------------------------------------------- validation
def _check_distribution(d: Distribution, name: str, source: str, key: str) -> None:
    lo, hi, unit, _udp, per_event_ok, _doc = PERTURBATIONS[name]
    unit_txt = f" {unit}" if unit else ""
    need = {"uniform": ("lo", "hi"), "normal": ("mean", "std"), "truncnormal": ("mean", "std", "lo", "hi"),
            "choice": ("values",), "fixed": ("value",)}[d.dist]
    for f in ("lo", "hi", "mean", "std", "value", "values"):
        given = getattr(d, f) not in (None, ())
        if f in need and not given:
            raise ConfigError(source, f"{key}.{f}", f"required for dist {d.dist!r} (needs {', '.join(need)})")
        if f not in need and given:
            raise ConfigError(source, f"{key}.{f}", f"not used by dist {d.dist!r} (needs {', '.join(need)})")
    if d.dist in ("uniform", "truncnormal") and not d.lo <= d.hi:
        raise ConfigError(source, f"{key}.hi", f"must be >= lo ({d.lo:g})")
    if d.per_event and not per_event_ok:
        raise ConfigError(source, f"{key}.per_event", "only the gust_* perturbations have per-event draws")
    s_lo, s_hi = d.support()
    if s_lo < lo or s_hi > hi:
        what = {"normal": "mean ± 6 std", "choice": "values"}.get(d.dist, "the bounds")
        sub = {"normal": "mean", "choice": "values"}.get(d.dist, "lo" if s_lo < lo else "hi")
        hint = " (use dist truncnormal with lo/hi)" if d.dist == "normal" else ""
        raise ConfigError(source, f"{key}.{sub}", f"{what} [{s_lo:g}, {s_hi:g}] leave the allowed range "
                                                 f"[{lo:g}, {hi:g}]{unit_txt}{hint}")


def controller_names() -> tuple[str, ...]:
    """The registered controller names, read at call time (another module may register more)."""
    from ..control import baselines
    return tuple(baselines.CONTROLLER_NAMES)


def validate(spec: CampaignSpec, source: str) -> None:
    """Cross-field checks that the schema cannot express; errors name the dotted key."""
    known = controller_names()
    for i, c in enumerate(spec.controllers):
        if c not in known:
            raise ConfigError(source, f"controllers[{i}]", f"{c!r} is not a registered controller "
                                                            f"(allowed: one of {', '.join(map(repr, known))})")
    if len(set(spec.controllers)) != len(spec.controllers):
        raise ConfigError(source, "controllers", "a controller is listed twice")
    if len(set(spec.scenarios)) != len(spec.scenarios):
        raise ConfigError(source, "scenarios", "a scenario is listed twice")
    if spec.comparison_window_s is not None and not spec.comparison_window_s[0] < spec.comparison_window_s[1]:
        raise ConfigError(source, "comparison_window_s", "must be [start, end] with start < end")
    active = spec.perturbations.active()
    for name, d in active.items():
        _check_distribution(d, name, source, f"perturbations.{name}")
    if "mean_wind_dir_rad" in active and "mean_wind_m_s" not in active:
        raise ConfigError(source, "perturbations.mean_wind_dir_rad", "needs perturbations.mean_wind_m_s")
    if spec.over == "udp":
        off = [n for n in active if not PERTURBATIONS[n][3]]
        if off:
            raise ConfigError(source, f"perturbations.{off[0]}",
                              "not available over UDP (the bundled sim has no such setting; in-process only): "
                              + ", ".join(n for n in PERTURBATIONS if not PERTURBATIONS[n][3]))


def load_spec(path: str | Path) -> CampaignSpec:
    spec = load_file(CampaignSpec, path)
    validate(spec, str(path))
    return spec


def spec_document(spec: CampaignSpec) -> dict:
    """The spec as plain data (what the store keeps to detect a changed spec on --resume)."""
    import json
    return json.loads(json.dumps(dataclasses.asdict(spec)))


def diff_documents(old, new, prefix: str = "") -> list[str]:
    """Dotted keys whose values differ between two spec documents."""
    if isinstance(old, dict) and isinstance(new, dict):
        out = []
        for k in sorted(set(old) | set(new)):
            key = f"{prefix}.{k}" if prefix else str(k)
            if k not in old or k not in new:
                out.append(key)
            else:
                out.extend(diff_documents(old[k], new[k], key))
        return out
    if isinstance(old, (list, tuple)) and isinstance(new, (list, tuple)) and len(old) == len(new):
        out = []
        for i, (a, b) in enumerate(zip(old, new)):
            out.extend(diff_documents(a, b, f"{prefix}[{i}]"))
        return out
    return [] if old == new else [prefix or "(top level)"]
