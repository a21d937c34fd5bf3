"""The variant search's criterion (tools/tune_variant.py ``score``, ``rank_key``): the paired win
rates, and feasibility from the draws' IADU(U) medians and from the nominal (unperturbed) flights'."""
from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def tv():
    spec = importlib.util.spec_from_file_location("tune_variant", ROOT / "tools" / "tune_variant.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def row(ise, iadu, status="ok"):
    return {"status": status, "ise_paper_pos": ise, "iadu_thrust_n": iadu}


def test_wins_are_paired_and_a_lost_run_loses(tv):
    variant = {"d0": row(1.0, 10.0), "d1": row(3.0, 10.0), "d2": row(1.0, 10.0, status="diverged")}
    comps = {"pid_cascade": {"d0": row(2.0, 20.0), "d1": row(2.0, 20.0), "d2": row(5.0, 20.0)}}
    s = tv.score(variant, comps)
    assert s["win_rate"]["pid_cascade"] == pytest.approx(1 / 3)     # won d0, lost d1, lost d2 (not flown)
    assert s["diverged"] == 1 and not s["feasible"]


def test_the_nominal_flights_decide_feasibility_where_the_draws_medians_do_not(tv):
    """The draws' median IADU(U) below every comparator's, but a nominal flight above one: not
    feasible; the same with the nominal flight below: feasible."""
    variant = {"d0": row(1.0, 100.0), "d1": row(1.0, 100.0)}
    comps = {"pid_cascade": {"d0": row(2.0, 200.0), "d1": row(2.0, 200.0)},
             "se3_geometric": {"d0": row(2.0, 150.0), "d1": row(2.0, 150.0)}}
    nominal_comps = {"pid_cascade": {"a": row(2.0, 5.45), "b": row(2.0, 12.9)},
                     "se3_geometric": {"a": row(2.0, 12.07), "b": row(2.0, 13.96)}}
    assert tv.score(variant, comps)["feasible"]                       # without nominal flights: as before
    over = tv.score(variant, comps, {"a": row(1.0, 6.54), "b": row(1.0, 12.8)}, nominal_comps)
    assert not over["feasible"] and over["nominal_iadu_u"]["a"]["pid_cascade"] == 5.45
    under = tv.score(variant, comps, {"a": row(1.0, 5.25), "b": row(1.0, 12.3)}, nominal_comps)
    assert under["feasible"]
    lost = tv.score(variant, comps, {"a": row(1.0, 5.25, status="diverged"), "b": row(1.0, 12.3)}, nominal_comps)
    assert not lost["feasible"]


def test_ranking_puts_feasibility_then_no_lost_run_before_the_win_rates(tv):
    a = {"feasible": False, "diverged": 0, "min_win": 0.82, "mean_win": 0.9, "median_ise_pos": 10.0}
    b = {"feasible": False, "diverged": 1, "min_win": 0.95, "mean_win": 0.97, "median_ise_pos": 9.0}
    c = {"feasible": True, "diverged": 0, "min_win": 0.6, "mean_win": 0.7, "median_ise_pos": 20.0}
    assert sorted([a, b, c], key=tv.rank_key, reverse=True) == [c, a, b]
