"""The latency-compensating state predictor (control/prediction.py) against a plant simulated here."""
import math

import pytest

from fc_companion.config import InnerLoopConfig
from fc_companion.control.prediction import StatePredictor
from fc_companion.datatypes import Command, VehicleState

M, G = 1.0, 9.81
MODEL = InnerLoopConfig(enabled=True, tau_s=(0.15, 0.15, 0.3), delay_s=(0.09, 0.09, 0.1), thrust_tau_s=0.05)


def cmd(att, thrust):
    return Command(0.0, thrust, att, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))


class Plant:
    """What the predictor assumes, written out independently at a fine step: the autopilot applies a
    setpoint L after it was computed; attitude first order + delay per axis; thrust first order;
    eq. 5 with a constant extra acceleration (drag-like bias)."""

    def __init__(self, L, bias=(0.0, 0.0, 0.0)):
        self.L, self.bias = L, bias
        self.t = 0.0
        self.pos, self.vel, self.att, self.thr = [0.0, 0.0, 1.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], M * G
        self.sent = []            # (time computed, att, thrust)

    def command(self, att, thrust):
        self.sent.append((self.t, att, thrust))

    def _in_effect(self, t):
        best = ((0.0, 0.0, 0.0), M * G)
        for tc, a, u in self.sent:
            if tc <= t - self.L + 1e-12:
                best = (a, u)
        return best

    def run(self, dt, h=5e-4):
        for _ in range(int(round(dt / h))):
            for i in range(3):
                c = self._in_effect(self.t - MODEL.delay_s[i])[0][i]
                self.att[i] += (c - self.att[i]) * (1 - math.exp(-h / MODEL.tau_s[i]))
            u = self._in_effect(self.t)[1]
            self.thr += (u - self.thr) * (1 - math.exp(-h / MODEL.thrust_tau_s))
            r, p, y = self.att
            k = self.thr / M
            a = ((math.cos(y) * math.sin(p) * math.cos(r) + math.sin(y) * math.sin(r)) * k + self.bias[0],
                 (math.sin(y) * math.sin(p) * math.cos(r) - math.cos(y) * math.sin(r)) * k + self.bias[1],
                 math.cos(p) * math.cos(r) * k - G + self.bias[2])
            for i in range(3):
                self.pos[i] += h * self.vel[i] + 0.5 * h * h * a[i]
                self.vel[i] += h * a[i]
            self.t += h

    def state(self):
        return VehicleState(self.t, tuple(self.pos), tuple(self.vel), tuple(self.att), (0.0, 0.0, 0.0))


def schedule(t):
    """Commands of a manoeuvring flight: tilts and thrust changing every few ticks."""
    return ((0.08 * math.sin(1.3 * t), -0.06 * math.cos(0.9 * t), 0.1 * math.sin(0.4 * t)),
            M * G * (1.0 + 0.05 * math.sin(2.1 * t)))


@pytest.mark.parametrize("L", [0.0, 0.05, 0.12])
def test_prediction_matches_the_plant_it_models(L):
    plant = Plant(L)
    pred = StatePredictor(MODEL, M, G, bias_tau_s=0.0)
    H = L + 0.09
    errs = []
    for i in range(160):
        st = plant.state()
        p = pred.predict(st, H, L)
        att, thr = schedule(st.t_s)
        plant.command(att, thr)
        pred.record(st.t_s, cmd(att, thr))
        if i > 100 and i % 15 == 0:
            # the truth H later: a copy of the plant run forward (the commands meanwhile are the ones
            # already sent: nothing new acts within H ≤ L + d on the attitude... except thrust after L)
            import copy
            fut = copy.deepcopy(plant)
            fut.run(H)
            errs.append((p, fut.state()))
        plant.run(0.01)
    for p, truth in errs:
        assert p.t_s == pytest.approx(truth.t_s, abs=1e-9)
        assert p.pos_m == pytest.approx(truth.pos_m, abs=2e-4)
        assert p.vel_m_s == pytest.approx(truth.vel_m_s, abs=2e-3)
        assert p.euler_rad[:2] == pytest.approx(truth.euler_rad[:2], abs=1e-3)


def test_bias_is_learnt_from_the_predictions_own_errors():
    plant = Plant(0.05, bias=(-0.4, 0.2, 0.0))
    pred = StatePredictor(MODEL, M, G, bias_tau_s=0.3)
    for _ in range(250):
        st = plant.state()
        pred.predict(st, 0.14, 0.05)
        att, thr = schedule(st.t_s)
        plant.command(att, thr)
        pred.record(st.t_s, cmd(att, thr))
        plant.run(0.01)
    assert pred.bias_m_s2 == pytest.approx((-0.4, 0.2, 0.0), abs=0.03)


def test_zero_horizon_is_the_state_and_bad_input_is_refused():
    pred = StatePredictor(MODEL, M, G)
    st = VehicleState(1.0, (1.0, 2.0, 3.0), (0.1, 0.0, 0.0), (0.0, 0.0, 0.2), (0.0, 0.0, 0.0))
    assert pred.predict(st, 0.0) == st
    with pytest.raises(ValueError):
        pred.predict(st, -0.1)
    with pytest.raises(ValueError):
        StatePredictor(InnerLoopConfig(enabled=False), M, G)
    pred.record(2.0, cmd((0.0, 0.0, 0.0), 9.81))
    with pytest.raises(ValueError, match="order"):
        pred.record(1.0, cmd((0.0, 0.0, 0.0), 9.81))


class RigidBody:
    """The paper plant's rotation as the torque-mode predictor assumes it, written out here with a
    fine RK4: J·ω̇ = τ − ω × Jω, Euler rates by eq. 6, the torque applied L after it was computed;
    translation eq. 5 with the thrust as commanded."""

    def __init__(self, L, J=(0.004, 0.004, 0.0084)):
        self.L, self.J = L, J
        self.t = 0.0
        self.x = [0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.3, -0.1, 0.2, 0.5, -0.4, 0.3]   # pos, vel, euler, body rates
        self.sent = []

    def command(self, torque, thrust):
        self.sent.append((self.t, torque, thrust))

    def _in_effect(self, t):
        best = ((0.0, 0.0, 0.0), M * G)
        for tc, tq, u in self.sent:
            if tc <= t - self.L + 1e-12:
                best = (tq, u)
        return best

    def f(self, t, x):
        tq, u = self._in_effect(t)
        jx, jy, jz = self.J
        r, p, y = x[6:9]
        wp, wq, wr = x[9:12]
        k = u / M
        acc = ((math.cos(y) * math.sin(p) * math.cos(r) + math.sin(y) * math.sin(r)) * k,
               (math.sin(y) * math.sin(p) * math.cos(r) - math.cos(y) * math.sin(r)) * k,
               math.cos(p) * math.cos(r) * k - G)
        de = (wp + math.sin(r) * math.tan(p) * wq + math.cos(r) * math.tan(p) * wr,
              math.cos(r) * wq - math.sin(r) * wr, (math.sin(r) * wq + math.cos(r) * wr) / math.cos(p))
        dw = ((tq[0] - (jz - jy) * wq * wr) / jx, (tq[1] - (jx - jz) * wr * wp) / jy, (tq[2] - (jy - jx) * wp * wq) / jz)
        return list(x[3:6]) + list(acc) + list(de) + list(dw)

    def run(self, dt, h=2.5e-4):
        for _ in range(int(round(dt / h))):
            t, x = self.t, self.x
            k1 = self.f(t, x)
            k2 = self.f(t + h / 2, [a + h / 2 * b for a, b in zip(x, k1)])
            k3 = self.f(t + h / 2, [a + h / 2 * b for a, b in zip(x, k2)])
            k4 = self.f(t + h, [a + h * b for a, b in zip(x, k3)])
            self.x = [a + h / 6 * (b + 2 * c + 2 * d + e) for a, b, c, d, e in zip(x, k1, k2, k3, k4)]
            self.t += h

    def state(self):
        x = self.x
        return VehicleState(self.t, tuple(x[0:3]), tuple(x[3:6]), tuple(x[6:9]), tuple(x[9:12]))


@pytest.mark.parametrize("L", [0.05, 0.12])
def test_torque_mode_prediction_matches_the_rigid_body(L):
    """Torque mode (no inner loop): the torques in flight integrated through the rigid body predict
    where the vehicle is L later (attitude within 2 mrad, rates within 0.02 rad/s, position 1 mm)."""
    plant = RigidBody(L)
    pred = StatePredictor(InnerLoopConfig(enabled=False), M, G, bias_tau_s=0.0, output="torque",
                          inertia_kg_m2=plant.J, step_s=0.001)
    checks = []
    for i in range(120):
        st = plant.state()
        p = pred.predict(st, L, L)
        tq = (0.004 * math.sin(2.0 * st.t_s), -0.003 * math.cos(1.5 * st.t_s), 0.002 * math.sin(0.7 * st.t_s))
        thr = M * G * (1.0 + 0.05 * math.sin(2.1 * st.t_s))
        plant.command(tq, thr)
        pred.record(st.t_s, Command(st.t_s, thr, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), tq, (0.0, 0.0, 0.0)))
        if i > 40 and i % 10 == 0:
            import copy
            fut = copy.deepcopy(plant)
            fut.run(L)
            checks.append((p, fut.state()))
        plant.run(0.01)
    for p, truth in checks:
        assert p.euler_rad == pytest.approx(truth.euler_rad, abs=2e-3)
        assert p.body_rate_rad_s == pytest.approx(truth.body_rate_rad_s, abs=0.02)
        assert p.pos_m == pytest.approx(truth.pos_m, abs=1e-3)
    with pytest.raises(ValueError, match="inertia"):
        StatePredictor(InnerLoopConfig(enabled=False), M, G, output="torque")


class _Recorder:
    """The controller interface, recording the state and reference it was given (a level hover)."""
    name = "recorder"

    def __init__(self):
        self.refs = []

    def reset(self):
        self.refs.clear()

    def update(self, t, state, ref):
        self.refs.append(ref)
        return cmd((0.0, 0.0, 0.0), M * G)


def _corner(t):
    """A waypoint path at 1 m/s turning at t = 1 s from +x to -y (the velocity steps there)."""
    from fc_companion.datatypes import Reference
    if t < 1.0:
        return Reference(t, (t, 0.0, 1.0), (1.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0, 0.0)
    return Reference(t, (1.0, -(t - 1.0), 1.0), (0.0, -1.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0, 0.0)


def test_the_reference_ahead_is_read_from_the_trajectory_when_it_is_given():
    """The reference a horizon ahead: extrapolated from the reference's velocity without a source
    (past a corner it runs on along the old leg), read from the trajectory with one (the turn
    commanded a horizon early, so that it takes effect at the corner)."""
    from fc_companion.control.prediction import PredictedController
    inner = _Recorder()
    p = PredictedController(inner, MODEL, M, G, link_delay_s=0.11, bias_feedforward=False)
    h = p.horizon_s()
    assert h == pytest.approx(0.2)
    state = VehicleState(0.9, (0.9, 0.0, 1.0), (1.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    p.update(0.9, state, _corner(0.9))
    taylor = inner.refs[-1]
    assert taylor.pos_m == pytest.approx((1.1, 0.0, 1.0)) and taylor.vel_m_s == pytest.approx((1.0, 0.0, 0.0))
    p.set_reference_source(_corner)
    p.update(0.91, state, _corner(0.91))
    ahead = inner.refs[-1]
    assert ahead.t_s == pytest.approx(1.11)
    assert ahead.pos_m == pytest.approx((1.0, -0.11, 1.0)) and ahead.vel_m_s == pytest.approx((0.0, -1.0, 0.0))
    # on a straight leg both agree
    p.update(0.2, state, _corner(0.2))
    p.set_reference_source(None)
    p.update(0.2, state, _corner(0.2))
    assert inner.refs[-1].pos_m == pytest.approx(inner.refs[-2].pos_m)
    assert inner.refs[-1].vel_m_s == pytest.approx(inner.refs[-2].vel_m_s)
