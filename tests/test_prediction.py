"""The latency-compensating state predictor (control/prediction.py) against a plant simulated here."""
import math

import pytest

from fc_companion.config import InnerLoopConfig
from fc_companion.control.prediction import StatePredictor
from fc_companion.types import Command, VehicleState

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
