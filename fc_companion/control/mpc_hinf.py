"""The integral predictive / nonlinear H∞ structure — the paper's "MPC + NL H∞ [75]" column.

Table 3 cites both of the paper's comparison columns to its reference [75], which public sources
suggest is Raffo, Ortega and Rubio, "An integral predictive/nonlinear H∞ control structure for a
quadrotor helicopter", Automatica 46(1) 2010 (PAPER_NOTES). Its text is not accessible here; what is
(its abstract: an MPC tracks the reference trajectory, a nonlinear H∞ controller stabilises the
rotational movements, both with integral action for zero steady-state error under sustained
disturbances; the paper's §3–4, which take its model and scenario) fixes the structure. The parts
are reconstructed from their standard forms (docs/comparators.md, comparator-mpchinf-*):

Translational: a linear MPC per channel (x, y, z) on the error model of eq. 10 with integral action,
state ξ = (∫e, e, ė), e = actual − desired, input v (ë = v + d), u = ẍ_d + v held over the MPC
sample T_s (exact zero-order-hold discretisation):
    min Σ_{j=1}^{N} ξ_jᵀQξ_j + Σ_{j=0}^{N−1} r·v_j²  (+ the terminal cost of the DARE in place of Q at j = N)
    s.t. v_j within what the thrust inversion can deliver (tilt and thrust limits, less ẍ_d)
one OSQP problem for the three channels, built once, warm-started, every T_s (a failed solve keeps the
previous move and is counted). With no bound active the first move is the infinite-horizon LQR's,
v = −K ξ (the terminal cost makes it so; tested). u_x, u_y, u_z → U, φ_d, θ_d by the paper's
thrust inversion (eq. 9–13, control/allocation.py), φ_d, θ_d filtered as for MPFISMC-BL (paper
fidelity: command-filter).

Rotational: state-feedback H∞ with integral action on eq. 8 (M(η) = J, C = 0: the paper's rotational
model, its B = I). For q̈ = u + w (w the disturbance acceleration, A_p/J), x̃ = (∫e, e, ė), the
performance output z = (ω₃∫e, ω₂e, ω₁ė, ω_u·v) with u = q̈_d + v, the game
min_v max_w ∫(‖z‖² − γ²‖w‖²) has (Hamilton–Jacobi–Isaacs, here its Riccati equation)
    AᵀP + PA + Q − P B (R⁻¹ − γ⁻²) Bᵀ P = 0,  Q = diag(ω₃², ω₂², ω₁²), R = ω_u²
and v = −R⁻¹BᵀP x̃ = −(k_I∫e + k_P e + k_D ė): the closed loop's L2 gain from w to z is at most γ
(``hinf_gains``; tested on the frequency response). On a general Lagrangian model M(η)η̈ + C(η, η̇)η̇ = τ
the same gains enter τ = M(η)(η̈_d + v) + C(η, η̇)η̇ — Raffo et al.'s nonlinear form; on eq. 8 it is
τ = J(η̈_d + v).

Fidelity items (docs/comparators.md): comparator-mpchinf-reconstructed (the structure from the abstract
and the citing paper; every equation above is the standard form, not [75]'s text); comparator-
mpchinf-mpc-error-model (the MPC's model, weights, horizon, bounds and terminal cost are ours: the
error model of eq. 10 with the integral state, the DARE's terminal cost, box bounds from the tilt and
thrust limits); comparator-mpchinf-sample-time (the MPC every control tick, T_s = 10 ms: at 50 ms the
staircase of held moves cost 6× the torque effort through the command filter's feed-forward);
comparator-mpchinf-hinf-on-eq8 (the H∞ law on the paper's rotational model eq. 8, where the HJI
solution is the game's Riccati equation and the law linear; Raffo et al.'s weights and gains not
accessible: ω's tuned by tools/tune_comparators.py); comparator-shared-command-filter (φ_d, θ_d and
their derivatives from MPFISMC-BL's command filter, control/attitude_reference.py); limits and
anti-windup as every controller's (integrals frozen while their channel saturates).
Pure: no I/O, no clock (OSQP is called in-process)."""
from __future__ import annotations

import dataclasses
import math

from fc_common.frames import body_rates_from_euler, quat_to_euler, wrap_pi

from ..config import ControllerConfig, MpcHinfConfig
from ..datatypes import Command, Reference, VehicleState, make_command, make_diagnostics
from .allocation import bodyz_to_attitude, invert_thrust, thrust_direction
from .attitude_reference import FilteredAttitude
from .sliding import integrate
from .tick import SampleGuard

__all__ = ["MpcHinf", "TranslationalMpc", "hinf_gains", "error_model", "lqr_gain", "scaled_gains"]

ZERO6 = (0.0,) * 6


def hinf_gains(w_int: float, w_pos: float, w_vel: float, w_u: float, gamma: float) -> tuple[float, float, float]:
    """(k_I, k_P, k_D) of the H∞ state feedback with integral action on q̈ = u + w (module
    docstring). Raises ValueError when γ ≤ ω_u (no stabilising solution of the game)."""
    import numpy as np
    from scipy.linalg import solve_continuous_are
    if not gamma > w_u > 0.0:
        raise ValueError(f"need gamma > w_u > 0 (got {gamma}, {w_u})")
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
    B = np.array([[0.0], [0.0], [1.0]])
    Q = np.diag([w_int ** 2, w_pos ** 2, w_vel ** 2])
    R = w_u ** 2
    r_eff = 1.0 / (1.0 / R - 1.0 / gamma ** 2)
    P = solve_continuous_are(A, B, Q, np.array([[r_eff]]))
    K = (B.T @ P).ravel() / R
    if not np.all(np.real(np.linalg.eigvals(A - B @ K[None, :])) < 0.0):
        raise ValueError("the H∞ gains do not stabilise the nominal loop (weights too small?)")
    return float(K[0]), float(K[1]), float(K[2])


def error_model(ts: float):
    """The error model (∫e, e, ė) of ë = v with v held over ts: (A_d, B_d), exact."""
    import numpy as np
    A = np.array([[1.0, ts, 0.5 * ts * ts], [0.0, 1.0, ts], [0.0, 0.0, 1.0]])
    B = np.array([ts ** 3 / 6.0, 0.5 * ts * ts, ts])
    return A, B


def lqr_gain(ts: float, q, r: float):
    """(K, P) of the discrete LQR of the error model: v = −K ξ, P the DARE's solution (the MPC's
    terminal cost)."""
    import numpy as np
    from scipy.linalg import solve_discrete_are
    A, B = error_model(ts)
    Bc = B[:, None]
    P = solve_discrete_are(A, Bc, np.diag(q), np.array([[r]]))
    K = np.linalg.solve(np.array([[r]]) + Bc.T @ P @ Bc, Bc.T @ P @ A).ravel()
    return K, P


def scaled_gains(g: MpcHinfConfig, s_pos: float = 1.0, s_att: float = 1.0) -> MpcHinfConfig:
    """The translational loop's bandwidth × s_pos: the MPC's state weights (∫e, e, ė) × (s⁶, s⁴, s²)
    (a time scaling of the LQR: its closed-loop poles × s); the rotational × s_att likewise on the H∞
    weights (ω₃, ω₂, ω₁) × (s³, s², s), ω_u and γ kept."""
    return dataclasses.replace(
        g, q_int=tuple(v * s_pos ** 6 for v in g.q_int), q_pos=tuple(v * s_pos ** 4 for v in g.q_pos),
        q_vel=tuple(v * s_pos ** 2 for v in g.q_vel),
        w_int=tuple(v * s_att ** 3 for v in g.w_int), w_pos=tuple(v * s_att ** 2 for v in g.w_pos),
        w_vel=tuple(v * s_att for v in g.w_vel))


class TranslationalMpc:
    """The three channels' MPC (module docstring) as one OSQP problem: variables (v_x[0..N−1],
    v_y[…], v_z[…]), cost ½VᵀHV + qᵀV with H block-diagonal, q = F·ξ₀ per channel, box bounds."""

    def __init__(self, g: MpcHinfConfig, sample_time_s: float | None = None):
        import numpy as np
        import osqp
        import scipy.sparse as sp
        self._np = np
        n = g.horizon
        ts = g.sample_time_s if sample_time_s is None else sample_time_s
        self.sample_time_s = ts
        self.n = n
        A, B = error_model(ts)
        blocks, self._F, self.K = [], [], []
        for c in range(3):
            q = (g.q_int[c], g.q_pos[c], g.q_vel[c])
            K, P = lqr_gain(ts, q, g.r_acc[c])
            Q = np.diag(q)
            # ξ_j = A^j ξ₀ + Σ_{l<j} A^{j−1−l} B v_l,  j = 1..N
            Apow = [np.linalg.matrix_power(A, j) for j in range(n + 1)]
            Gam = np.zeros((3 * n, n))
            Phi = np.zeros((3 * n, 3))
            Qbar = np.zeros((3 * n, 3 * n))
            for j in range(1, n + 1):
                Phi[3 * (j - 1):3 * j] = Apow[j]
                for l in range(j):
                    Gam[3 * (j - 1):3 * j, l] = Apow[j - 1 - l] @ B
                Qbar[3 * (j - 1):3 * j, 3 * (j - 1):3 * j] = P if j == n else Q
            H = Gam.T @ Qbar @ Gam + g.r_acc[c] * np.eye(n)
            blocks.append(0.5 * (H + H.T))
            self._F.append(Gam.T @ Qbar @ Phi)
            self.K.append(K)
        Hfull = sp.block_diag(blocks, format="csc")
        self._problem = (sp.triu(Hfull, format="csc"), np.zeros(3 * n), sp.identity(3 * n, format="csc"),
                         -np.ones(3 * n), np.ones(3 * n))
        self._osqp = osqp
        self._settings = dict(eps_abs=1e-9, eps_rel=1e-9, polishing=False, max_iter=10000, verbose=False,
                              warm_starting=True)
        self._solved = int(osqp.SolverStatus.OSQP_SOLVED)
        self.reset()

    def reset(self) -> None:
        self._solver = self._osqp.OSQP()
        self._solver.setup(*self._problem, **self._settings)
        self.failures = 0
        self.solves = 0

    def solve(self, xi0, lo, hi) -> tuple[tuple[float, float, float], bool]:
        """The first moves (v_x, v_y, v_z) for the error states ``xi0`` (three (∫e, e, ė)) and the
        bounds lo ≤ v ≤ hi per channel (held over the horizon); (moves, solved)."""
        np, n = self._np, self.n
        q = np.concatenate([self._F[c] @ np.asarray(xi0[c], float) for c in range(3)])
        lo_v = np.repeat(np.asarray(lo, float), n)
        hi_v = np.repeat(np.asarray(hi, float), n)
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(lo_v)) and np.all(np.isfinite(hi_v))):
            self.failures += 1
            return (0.0, 0.0, 0.0), False
        self._solver.update(q=q, l=lo_v, u=hi_v)
        res = self._solver.solve(raise_error=False)
        x = res.x
        if res.info.status_val != self._solved or x is None or not np.all(np.isfinite(x)):
            self.failures += 1
            return (0.0, 0.0, 0.0), False
        self.solves += 1
        x = np.minimum(np.maximum(x, lo_v), hi_v)
        return (float(x[0]), float(x[n]), float(x[2 * n])), True


class MpcHinf:
    name = "mpc_hinf"

    def __init__(self, cfg: ControllerConfig, control_period_s: float = 0.01, gains: MpcHinfConfig | None = None,
                 name: str | None = None):
        if not control_period_s > 0.0:
            raise ValueError("control_period_s must be > 0")
        self.cfg = cfg
        self.gains = g = gains if gains is not None else cfg.mpc_hinf
        if name:
            self.name = name
        self.dt_nominal = control_period_s
        # the MPC's sample: never shorter than the control period (a move is held at least a tick)
        self._ts = max(g.sample_time_s, control_period_s)
        self._mpc = TranslationalMpc(g, self._ts)
        self.hinf = tuple(hinf_gains(g.w_int[i], g.w_pos[i], g.w_vel[i], g.w_u[i], g.gamma[i]) for i in range(3))
        self._ilim = g.integral_limit.as_tuple()
        self._J = tuple(cfg.inertia_kg_m2)
        self._att = FilteredAttitude(cfg.command_filter, control_period_s)
        lim = cfg.limits
        m, gr = cfg.mass_kg, cfg.gravity_m_s2
        a_xy = gr * math.tan(lim.tilt_max_rad)
        self._u_lo = (-a_xy, -a_xy, lim.thrust_min_n / m - gr)
        self._u_hi = (a_xy, a_xy, lim.thrust_max_n / m - gr)
        self._guard = SampleGuard()
        self.reset()

    def reset(self) -> None:
        self._guard.reset()
        self._att.reset()
        self._mpc.reset()
        self._I = [0.0] * 6
        self._freeze = [False] * 6
        self._v = (0.0, 0.0, 0.0)
        self._t_mpc: float | None = None

    @property
    def mpc_failures(self) -> int:
        return self._mpc.failures

    def update(self, t: float, state: VehicleState, ref: Reference) -> Command:
        dt, first, held = self._guard.begin(t, state, ref)
        if held is not None:
            return held
        cfg, lim = self.cfg, self.cfg.limits
        I, fr, ilim = self._I, self._freeze, self._ilim
        e = [state.pos_m[i] - ref.pos_m[i] for i in range(3)]
        de = [state.vel_m_s[i] - ref.vel_m_s[i] for i in range(3)]
        if dt > 0.0:
            for i in range(3):
                I[i] = integrate(I[i], e[i], dt, fr[i], ilim[i])
        ts = state.t_s
        status = "held"
        if self._t_mpc is None or ts - self._t_mpc >= self._ts - 1e-9:
            acc = ref.acc_m_s2
            lo = tuple(self._u_lo[i] - acc[i] for i in range(3))
            hi = tuple(max(self._u_hi[i] - acc[i], lo[i]) for i in range(3))
            v, ok = self._mpc.solve([(I[i], e[i], de[i]) for i in range(3)], lo, hi)
            if ok:
                self._v = v
            status = "solved" if ok else "failed"
            self._t_mpc = ts
        u_t = tuple(ref.acc_m_s2[i] + self._v[i] for i in range(3))
        phi, theta, psi = state.euler_rad
        ta = invert_thrust(u_t[0], u_t[1], u_t[2], psi, cfg.mass_kg, cfg.gravity_m_s2, lim.thrust_min_n,
                           lim.thrust_max_n, lim.tilt_max_rad)
        (phid, dphid, ddphid), (thd, dthd, ddthd) = self._att.step(ta.roll_rad, ta.pitch_rad, dt)
        p, q, r = state.body_rate_rad_s
        sr, cr = math.sin(phi), math.cos(phi)
        cp, tp = math.cos(theta), math.tan(theta)
        dphi, dtheta, dpsi = p + sr * tp * q + cr * tp * r, cr * q - sr * r, (sr * q + cr * r) / cp   # eq. 6
        rot = ((phi - phid, dphi - dphid, ddphid), (theta - thd, dtheta - dthd, ddthd),
               (wrap_pi(psi - ref.yaw_rad), dpsi - ref.yaw_rate_rad_s, ref.yaw_acc_rad_s2))
        umax = lim.ang_acc_max_rad_s2
        u_r, sat = [], []
        for j, (ej, dej, acc_d) in enumerate(rot):
            i = 3 + j
            if dt > 0.0:
                I[i] = integrate(I[i], ej, dt, fr[i], ilim[i])
            ki, kp, kd = self.hinf[j]
            u = acc_d - (ki * I[i] + kp * ej + kd * dej)              # τ = J(η̈_d + v) on eq. 8
            sat.append(u > umax[j] or u < -umax[j])
            u_r.append(min(max(u, -umax[j]), umax[j]))
        fr[0] = fr[1] = ta.tilt_saturated or ta.thrust_saturated
        fr[2] = ta.thrust_saturated
        fr[3], fr[4], fr[5] = sat
        J = self._J
        torque = (J[0] * u_r[0], J[1] * u_r[1], J[2] * u_r[2])
        rmax = lim.rate_max_rad_s
        rates = body_rates_from_euler(phi, theta, dphid, dthd, ref.yaw_rate_rad_s)
        rates = tuple(min(max(rates[i], -rmax[i]), rmax[i]) for i in range(3))
        att_q = bodyz_to_attitude(*thrust_direction(phid, thd, psi), ref.yaw_rad)
        err = (e[0], e[1], e[2], rot[0][0], rot[1][0], rot[2][0])
        diag = make_diagnostics(err, ZERO6, ZERO6, ZERO6, u_t + tuple(u_r), status, self._mpc.failures,
                                ta.thrust_saturated, ta.tilt_saturated, any(sat))
        cmd = make_command(t, ta.thrust_n, quat_to_euler(att_q), rates, torque, tuple(u_r), diag, att_q)
        return self._guard.commit(t, state, cmd)
