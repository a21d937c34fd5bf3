"""The one in-process flight loop: a scenario's plant (fc_sim/plant.py) and disturbances, its
reference and one controller, without MAVLink in between — what ``fc-companion repro``, the
campaigns, the benches and the tools fly.

    sc = load_scenario("paper.yaml")
    rec = fly(sc, "mpfismc_bl")                         # a FlightRecord: histories at the control rate
    rec = fly(sc, "mpfismc_bl", LoopEffects(state_delay_steps=20, noise_std=(0.01, 0, 0, 0)))
    rec = fly_firmware("sim_px4.yaml", controller, traj, 45.0)   # on the bundled sim's firmware (attitude mode)

This is the one module of ``fc_companion`` that imports ``fc_sim``: the in-process flight needs the
plant without MAVLink in between.
"""
from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fc_common.paths import bundled_config
from fc_common.schema import ConfigError, load_file, param
from fc_sim.wind import DisturbanceConfig, DisturbanceGenerator, dryden_sigmas  # noqa: F401 (campaign)
from fc_sim.plant import Plant, PlantConfig

from .config import ControllerConfig
from .control.baselines import CONTROLLER_NAMES, make_controller
from .trajectory import TrajectoryConfig, make_trajectory
from .datatypes import make_state

log = logging.getLogger(__name__)

__all__ = ["InitialState", "ScenarioConfig", "load_scenario", "FlightRecord", "LoopEffects", "fly",
           "plant_chunk_timing", "dryden_sigmas", "hover_autopilot", "firmware_state", "firmware_step_response",
           "firmware_inner_loop_truth", "fly_firmware"]


@dataclass(frozen=True)
class InitialState:
    pos_m: tuple[float, ...] = param((0.0, 0.5, 0.5), lo=-1e4, hi=1e4, length=3, unit="m")
    vel_m_s: tuple[float, ...] = param((0.0, 0.0, 0.0), lo=-100.0, hi=100.0, length=3, unit="m/s")
    euler_rad: tuple[float, ...] = param((0.5, 0.0, 0.0), lo=-math.pi, hi=math.pi, length=3, unit="rad",
                                         doc="roll, pitch, yaw; PAPER_NOTES: roll 0.5 (default reading)")
    body_rate_rad_s: tuple[float, ...] = param((0.0, 0.0, 0.0), lo=-50.0, hi=50.0, length=3, unit="rad/s")


@dataclass(frozen=True)
class ScenarioConfig:
    """One in-process experiment (configs/paper.yaml, configs/rigid_body_dryden.yaml)."""

    name: str = param("paper", doc="label of the scenario in tables and figures")
    control_rate_hz: float = param(100.0, lo=1.0, hi=2000.0, unit="Hz")
    comparison_window_s: tuple[float, ...] = param((0.0, 40.0), lo=0.0, hi=1e5, length=2, unit="s",
                                                   doc="window of the paper-comparable indices")
    controllers: tuple[str, ...] = param(CONTROLLER_NAMES, choices=CONTROLLER_NAMES,
                                         doc="controllers flown, in table order")
    variants: tuple[str, ...] = param(("yaw_offset",), choices=("yaw_offset",),
                                      doc="extra runs of mpfismc_bl: yaw_offset = §4's literal ψ(0) = 0.5")
    fly_away_m: float = param(50.0, lo=1.0, hi=1e5, unit="m", doc="abort when the error exceeds this")
    initial: InitialState = param(default_factory=InitialState)
    trajectory: TrajectoryConfig = param(default_factory=TrajectoryConfig)
    controller: ControllerConfig = param(default_factory=ControllerConfig)
    plant: PlantConfig = param(default_factory=PlantConfig)
    disturbances: DisturbanceConfig = param(default_factory=DisturbanceConfig)


def load_scenario(path: str | Path | None = None) -> ScenarioConfig:
    """A scenario YAML (default: the bundled configs/paper.yaml)."""
    return load_file(ScenarioConfig, path if path is not None else bundled_config("paper.yaml"))


@dataclass
class FlightRecord:
    """Histories of one in-process flight, sampled at the control rate."""

    controller: str
    status: str                    # "ok", "nan", "fly_away"
    reason: str
    t: np.ndarray
    pos: np.ndarray                # (n, 3)
    ref_pos: np.ndarray
    euler: np.ndarray
    att_cmd: np.ndarray            # φ_d, θ_d, ψ_d
    error: np.ndarray              # (n, 6) actual − desired
    thrust_n: np.ndarray
    torque_nm: np.ndarray
    ang_acc: np.ndarray
    s: np.ndarray
    k: np.ndarray
    lam: np.ndarray
    mpc_failures: int
    wall_s: float
    update_us: np.ndarray          # controller.update wall time per tick
    mpc_solved: np.ndarray         # ticks on which the MPC ran
    saturated: np.ndarray | None = None   # ticks with thrust, tilt or torque saturated


@dataclass(frozen=True)
class LoopEffects:
    """What a campaign adds to the in-process loop (fc_companion/campaign): all off by default, and
    then :func:`fly` flies the plain loop, bit for bit (tests/test_campaign_flight.py).

    * transport delays, in plant steps (1 ms at 1 kHz): the state fed to the controller at t is the
      plant's state at t − state_delay; a command computed at t reaches the plant at t + command_delay
      (until the first one arrives the plant gets its hover input);
    * sensor noise: white Gaussian noise of the given σ added to each component of the (delayed)
      state fed to the controller, drawn per control tick from ``noise_seed``;
    * ``thrust_gain``: the plant produces gain × the commanded collective thrust (a hover-thrust error
      of the controller's model); ``thrust_limit_n``: the commanded collective is clipped there before
      the plant (an actuator limit on the ``paper`` model, which has none; the rigid body saturates in
      its motors instead);
    * ``wall_timeout_s``: the flight stops with status "timeout" after this much wall time.
    None of these is in the paper (docs/paper_fidelity.md#campaign-perturbations): they are the campaign's perturbations."""

    state_delay_steps: int = 0
    command_delay_steps: int = 0
    noise_std: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)   # pos m, vel m/s, euler rad, rates rad/s
    noise_seed: int = 0
    thrust_gain: float = 1.0
    thrust_limit_n: float = math.inf
    wall_timeout_s: float = math.inf


def fly(sc: ScenarioConfig, controller_name: str, effects: LoopEffects | None = None,
        initial: InitialState | None = None, fuzzy=None, mpc=None, progress: bool = False) -> FlightRecord:
    """Fly the scenario in-process with one controller: the plant at its own rate, the control at
    ``sc.control_rate_hz`` with a zero-order hold, the campaign's :class:`LoopEffects` (delay lines,
    sensor noise, thrust gain and limit, a wall-time limit) in the loop when given; saturation
    recorded per tick. The plant and the controller are the same pure objects whatever the effects:
    only the wiring between them changes (with none, the state of tick i is the plant's at its
    start and its command drives the plant's next period)."""
    eff = effects or LoopEffects()
    initial = initial or sc.initial
    plant = Plant(sc.plant)
    dt_plant = 1.0 / sc.plant.rate_hz
    dt_ctrl = 1.0 / sc.control_rate_hz
    sub = int(round(dt_ctrl / dt_plant))
    if abs(sub * dt_plant - dt_ctrl) > 1e-9 or sub < 1:
        raise ConfigError("scenario", "control_rate_hz",
                          f"the plant rate ({sc.plant.rate_hz} Hz) must be a multiple of the control rate")
    duration = sc.trajectory.duration_s
    n_ticks = int(round(duration / dt_ctrl))
    # the MPFISMC family with its tick compiled (the same commands as over MAVLink, at ~0.4 of the cost)
    ctrl = make_controller(sc.controller, controller_name, dt_ctrl, fuzzy=fuzzy, mpc=mpc, compiled=True)
    traj = make_trajectory(sc.trajectory, tuple(initial.pos_m), initial.euler_rad[2])
    if sc.controller.design.reference_ahead == "trajectory":
        _give_trajectory(ctrl, traj)
    rows = DisturbanceGenerator.for_plant(sc.disturbances, sc.plant).rows_at(0, n_ticks * sub)
    x = plant.initial_state(initial.pos_m, initial.vel_m_s, initial.euler_rad, initial.body_rate_rad_s)
    # state delay d = q·sub + r plant steps: the state of tick i is observed in chunk i − q − 1 at
    # offset sub − r (r > 0), or at the start of chunk i − q (r = 0)
    q_s, r_s = divmod(max(0, eff.state_delay_steps), sub)
    obs_off = sub - r_s if r_s else None
    lag_s = q_s + (1 if r_s else 0)
    # command delay: the command of tick i reaches the plant at step (i + q_c)·sub + r_c
    q_c, r_c = divmod(max(0, eff.command_delay_steps), sub)
    cuts = sorted({c for c in (r_c, obs_off) if c and 0 < c < sub})
    sigma = tuple(float(v) for v in eff.noise_std)
    noisy = any(v > 0.0 for v in sigma)
    rng = np.random.default_rng(eff.noise_seed) if noisy else None
    delayed = lag_s > 0 or q_c > 0 or r_c > 0
    hover = plant.hover_input()
    observed: list = []                        # observation per chunk (offset obs_off), or per tick start
    inputs: list = []                          # plant input of the command of each tick
    initial_obs = plant.observe(x)

    rec: list[tuple] = []
    sat = np.zeros(n_ticks, bool)
    upd_ns = np.empty(n_ticks)
    solved = np.zeros(n_ticks, bool)
    status, reason = "ok", ""
    perf = time.perf_counter_ns
    t_wall = time.perf_counter()
    last_log = t_wall
    for i in range(n_ticks):
        t = i * dt_ctrl
        now_obs = plant.observe(x)
        if lag_s == 0:
            pos, vel, eul, rates = now_obs
        else:
            if obs_off is None:
                observed.append(now_obs)
            j = i - lag_s
            pos, vel, eul, rates = observed[j] if j >= 0 else initial_obs
        if noisy:
            n = rng.standard_normal(12)
            pos = tuple(pos[k] + sigma[0] * n[k] for k in range(3))
            vel = tuple(vel[k] + sigma[1] * n[3 + k] for k in range(3))
            eul = tuple(eul[k] + sigma[2] * n[6 + k] for k in range(3))
            rates = tuple(rates[k] + sigma[3] * n[9 + k] for k in range(3))
        ref = traj(t)
        state = make_state(t, pos, vel, eul, rates)
        t0 = perf()
        try:
            cmd = ctrl.update(t, state, ref)
        except ValueError as exc:                  # non-finite state: the flight diverged
            status, reason = "nan", f"t={t:.2f}s: {exc}"
            break
        upd_ns[i] = perf() - t0
        d = cmd.diag
        solved[i] = d.mpc_status in ("solved", "failed")
        sat[i] = d.thrust_saturated or d.tilt_saturated or d.torque_saturated
        true_pos, _, true_eul, _ = now_obs
        # the recorded error is the true state's (the controller's own error, shifted by what the
        # delay and the noise hid from it), against the controller's own desired values
        err = d.error
        if noisy or lag_s:
            seen = tuple(pos) + tuple(eul)
            true = tuple(true_pos) + tuple(true_eul)
            err = tuple(err[k] + (true[k] - seen[k]) for k in range(6))
        rec.append((t, true_pos, ref.pos_m, true_eul, cmd.attitude_rad, err, cmd.thrust_n, cmd.torque_nm,
                    cmd.ang_acc_rad_s2, d.s, d.k, d.lam))
        if abs(err[0]) + abs(err[1]) + abs(err[2]) > sc.fly_away_m:
            status, reason = "fly_away", f"t={t:.2f}s: position error beyond {sc.fly_away_m} m"
            break
        thrust = min(cmd.thrust_n * eff.thrust_gain, eff.thrust_limit_n)
        u_now = plant.input_from_wrench(thrust, cmd.torque_nm)
        k0 = i * sub
        if not delayed and obs_off is None:
            x = plant.step(x, u_now, rows[k0:k0 + sub], dt_plant)
        else:
            inputs.append(u_now)
            ic = i - q_c                        # the command that arrives at the start of this chunk's tail
            u_late = inputs[ic] if ic >= 0 else hover
            u_early = inputs[ic - 1] if ic - 1 >= 0 else hover
            lo = 0
            for c in cuts + [sub]:
                u = u_early if lo < r_c else u_late
                x = plant.step(x, u, rows[k0 + lo:k0 + c], dt_plant)
                if c == obs_off:
                    observed.append(plant.observe(x))
                lo = c
        if i % 100 == 99:
            now_wall = time.perf_counter()
            if now_wall - t_wall > eff.wall_timeout_s:
                status, reason = "timeout", f"t={t:.2f}s: wall time beyond {eff.wall_timeout_s:g} s"
                break
            if progress and now_wall - last_log > 2.0:
                last_log = now_wall
                log.info("%s: t = %.1f / %.1f s", controller_name, t, duration)
    wall = time.perf_counter() - t_wall
    n = len(rec)
    cols = list(zip(*rec)) if rec else [[] for _ in range(12)]

    def arr(j, width=None):
        a = np.asarray(cols[j], float)
        return a.reshape(n, width) if width else a

    return FlightRecord(controller_name, status, reason, arr(0), arr(1, 3), arr(2, 3), arr(3, 3), arr(4, 3),
                        arr(5, 6), arr(6), arr(7, 3), arr(8, 3), arr(9, 6), arr(10, 6), arr(11, 6),
                        ctrl.mpc_failures, wall, upd_ns[:n] / 1e3, solved[:n], sat[:n])


def plant_chunk_timing(sc: ScenarioConfig, n_chunks: int = 5000) -> dict:
    """µs per plant call of one control period (the RK4 sub-steps with the input held), hovering with
    the scenario's disturbance rows (a measurement for ``fc-companion bench``)."""
    from .analysis.indices import timing_stats
    plant = Plant(sc.plant)
    dt = 1.0 / sc.plant.rate_hz
    sub = int(round(sc.plant.rate_hz / sc.control_rate_hz))
    rows = DisturbanceGenerator.for_plant(sc.disturbances, sc.plant).rows_at(0, sub * n_chunks)
    x = plant.initial_state((0.0, 0.0, 1.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    u = plant.hover_input()
    x = plant.step(x, u, rows[:sub], dt)            # compile / load
    ns = np.empty(n_chunks)
    perf = time.perf_counter_ns
    for i in range(n_chunks):
        t0 = perf()
        x = plant.step(x, u, rows[i * sub:(i + 1) * sub], dt)
        ns[i] = perf() - t0
    out = timing_stats(ns / 1e3)
    out["steps_per_chunk"] = sub
    return out


# ---------------------------------------------------------------- the bundled sim's firmware in the loop
# The same loop with the bundled sim's firmware (fc_sim/firmware/: the autopilot's attitude and rate
# loops, mixer, plant) between the controller and the plant, in attitude mode, without MAVLink: the
# order of events of a lockstep flight over UDP (state at t → command → the firmware flies it for one
# control period). The inner loop's truth for a preset (step responses, their fit) and attitude-mode
# flights of any controller on it; ``tools/sim_inprocess.py`` and the inner-loop tests fly these.

def hover_autopilot(sim_config, pos_m=(0.0, 0.0, 2.0), yaw_rad: float = 0.0, disturbances: bool = False):
    """The preset's firmware + plant (``sim_config``: a ``fc_sim`` YAML path, a bundled name or a
    loaded ``SimConfig``) airborne in hover, already in OFFBOARD with a level attitude setpoint at the
    hover thrust; calm air unless ``disturbances``."""
    import dataclasses

    from fc_common.frames import euler_to_quat
    from fc_sim import firmware as fw
    from fc_common.paths import resolve_config
    from fc_sim.config import SimConfig, load_config
    sc = sim_config if isinstance(sim_config, SimConfig) else load_config(resolve_config(sim_config))
    start = fw.StartConfig(airborne=True, pos_m=tuple(pos_m), euler_rad=(0.0, 0.0, yaw_rad), armed=True,
                           mode="hold")
    scen = dataclasses.replace(sc.scenario, engage_state=dataclasses.replace(sc.scenario.engage_state,
                                                                             enabled=False))
    ap = fw.Autopilot(sc.plant, sc.firmware, sc.disturbances if disturbances else None, start, scen)
    ap.setpoint_attitude(euler_to_quat(0.0, 0.0, yaw_rad), ap.hover_thrust, 0)
    r = ap.request_mode(1, fw.MAIN_OFFBOARD, 0)
    if not r.ok:
        raise RuntimeError(f"OFFBOARD refused: {r.text}")
    return ap


def firmware_state(ap) -> tuple:
    """(pos, vel, euler, body rates) of the firmware's observation, paper frame."""
    from fc_sim import firmware as fw
    o = ap.obs
    return (tuple(o[fw.OB_POS:fw.OB_POS + 3]), tuple(o[fw.OB_VEL:fw.OB_VEL + 3]),
            tuple(o[fw.OB_EULER:fw.OB_EULER + 3]), tuple(o[fw.OB_RATE:fw.OB_RATE + 3]))


def firmware_step_response(sim_config, axis: int, amplitude_rad: float = 0.05, duration_s: float = 3.0,
                           lead_s: float = 0.2, control_period_s: float = 0.01):
    """(t, command, angle) of one attitude axis (0 roll, 1 pitch, 2 yaw) for a step of the command
    held at the control period, thrust at hover; the samples are the state each tick sees."""
    from fc_common.frames import euler_to_quat
    ap = hover_autopilot(sim_config)
    n_sub = int(round(control_period_s / ap.dt_s))
    n = int(round(duration_s / control_period_s))
    t, u, y = np.empty(n), np.empty(n), np.empty(n)
    t0 = ap.t_s
    for i in range(n):
        ti = ap.t_s - t0
        ang = [0.0, 0.0, 0.0]
        if ti >= lead_s - 1e-12:
            ang[axis] = amplitude_rad
        _, _, eul, _ = firmware_state(ap)
        t[i], u[i], y[i] = ti, ang[axis], eul[axis]
        ap.setpoint_attitude(euler_to_quat(*ang), ap.hover_thrust, 0)
        ap.advance(n_sub)
    return t, u, y


def firmware_inner_loop_truth(sim_config, amplitude_rad: float = 0.05, control_period_s: float = 0.01):
    """First order + delay fitted to the preset's step responses, per axis (the identify fit)."""
    from .control.inner_loop import fit_first_order_delay
    out = []
    for axis in range(3):
        t, u, y = firmware_step_response(sim_config, axis, amplitude_rad, control_period_s=control_period_s)
        out.append(fit_first_order_delay(t, u, y, fit_offset=False))
    return out


def _give_trajectory(controller, traj) -> None:
    """``design.reference_ahead: trajectory``: a controller flown on the predicted state reads its
    reference ahead from the trajectory (as the daemon gives it the mission's: control/prediction.py
    ``set_reference_source``)."""
    setter = getattr(controller, "set_reference_source", None)
    if setter is not None:
        setter(traj)


def fly_firmware(sim_config, controller, traj, duration_s: float, *, control_period_s: float = 0.01,
                 start_pos=None, disturbances: bool = True, delay_ticks: int = 0,
                 fly_away_m: float = 50.0) -> dict:
    """Attitude-mode flight on the preset's firmware: each tick the controller sees the state, its
    attitude setpoint (``attitude_q``, or the Euler angles if it has none) and thrust (normalised by
    the firmware's hover thrust) go to the firmware, which flies them for one period. ``delay_ticks``:
    the setpoint arrives that many periods late (a link delay). Stops early where the state is not
    finite or the error exceeds ``fly_away_m``. Returns per-tick arrays: t, pos, ref, euler, att_cmd
    (roll, pitch, yaw), thrust_n, tilt_sat."""
    from fc_common.frames import euler_to_quat
    r0 = traj(0.0)
    ap = hover_autopilot(sim_config, pos_m=start_pos or r0.pos_m, yaw_rad=r0.yaw_rad, disturbances=disturbances)
    n_sub = int(round(control_period_s / ap.dt_s))
    n = int(round(duration_s / control_period_s))
    mg = ap.mass_kg * ap.plant_cfg.vehicle.gravity_m_s2
    rec = {k: [] for k in ("t", "pos", "ref", "euler", "att_cmd", "thrust_n", "tilt_sat")}
    queue = []
    t0 = ap.t_s
    for _ in range(n):
        t = ap.t_s - t0
        pos, vel, eul, rates = firmware_state(ap)
        ref = traj(t)
        cmd = controller.update(t, make_state(t, pos, vel, eul, rates), ref)
        q = cmd.attitude_q if getattr(cmd, "attitude_q", None) is not None else euler_to_quat(*cmd.attitude_rad)
        queue.append((q, min(max(cmd.thrust_n / mg * ap.hover_thrust, 0.0), 1.0)))
        if len(queue) > delay_ticks:
            qq, thr = queue.pop(0)
            ap.setpoint_attitude(qq, thr, 0)
        rec["t"].append(t)
        rec["pos"].append(pos)
        rec["ref"].append(ref.pos_m)
        rec["euler"].append(eul)
        rec["att_cmd"].append(cmd.attitude_rad)
        rec["thrust_n"].append(cmd.thrust_n)
        rec["tilt_sat"].append(bool(cmd.diag.tilt_saturated) if cmd.diag is not None else False)
        ap.advance(n_sub)
        if not all(math.isfinite(v) for v in pos) or max(abs(p - r) for p, r in zip(pos, ref.pos_m)) > fly_away_m:
            break
    return {k: np.asarray(v) for k, v in rec.items()}
