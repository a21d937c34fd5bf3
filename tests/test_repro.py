"""The paper scenario in-process: finite, tracks within stated bounds, bit-identical twice."""
import json

import numpy as np
import pytest

from fc_companion import cli
from fc_companion.inprocess import fly, load_scenario
from fc_companion.repro import summarize


@pytest.fixture(scope="module")
def scenario():
    return load_scenario()


@pytest.fixture(scope="module")
def flight(scenario):
    return fly(scenario, "mpfismc_bl")


def test_paper_scenario_is_finite_and_tracks(flight, scenario):
    assert flight.status == "ok" and flight.t.size == 5000
    assert np.all(np.isfinite(flight.error))
    after = flight.t > 5.0                         # after the initial offset (0.5 m, 0.5 rad) is gone
    max_err = np.abs(flight.error[after]).max(axis=0)
    # bounds stated from the in-process results (docs/results.md): 10 cm, 0.15 rad
    assert np.all(max_err[:3] < 0.10), max_err
    assert np.all(max_err[3:] < 0.15), max_err
    s = summarize(scenario, flight)
    assert s["mpc_failures"] == 0
    # the faithful MPC sits at k_max much of the time (PAPER_NOTES predicts it)
    assert s["gain_bounds"]["y"]["at_max"] > 0.5


@pytest.mark.slow                # long: not in make test-fast
def test_two_runs_are_bit_identical(flight, scenario):
    again = fly(scenario, "mpfismc_bl")
    for name in ("pos", "euler", "thrust_n", "torque_nm", "k", "lam", "s"):
        assert np.array_equal(getattr(flight, name), getattr(again, name)), name


def test_fixed_kmin_drifts_under_the_gusts(scenario):
    """k_min = 1 is below the 1.35 m/s² gust (eq. 35 unmet by the paper's own numbers)."""
    rec = fly(scenario, "ismc_bl_kmin")
    assert np.abs(rec.error[rec.t > 10.0, 0]).max() > 0.5


@pytest.mark.slow                # long: not in make test-fast
def test_rigid_body_dryden_scenario_flies():
    sc = load_scenario("configs/rigid_body_dryden.yaml")
    rec = fly(sc, "mpfismc_bl")
    assert rec.status == "ok"
    assert np.abs(rec.error[rec.t > 5.0, :3]).max() < 0.5


@pytest.mark.slow                # long: not in make test-fast
def test_repro_cli_writes_json_and_table(tmp_path, capsys):
    out = tmp_path / "r.json"
    code = cli.main(["repro", "--controllers", "mpfismc_bl,pid_cascade", "--no-variants", "--json", str(out)])
    assert code == 0
    text = capsys.readouterr().out
    assert "ISE_paper" in text and "paper:mpc_nl_hinf" in text
    data = json.loads(out.read_text())
    assert set(data["controllers"]) == {"mpfismc_bl", "pid_cascade"}
    assert set(data["controllers"]["mpfismc_bl"]["ise"]) == {"x", "y", "z", "phi", "theta", "psi"}
    assert set(data["controllers"]["mpfismc_bl"]["iadu"]) == {"U", "tau_phi", "tau_theta", "tau_psi"}
    assert data["paper"]["ise_paper"]["mpfismc_bl"]["x"] == 14.8820


def test_bad_config_exits_2(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("controller:\n  mpc:\n    k_maxx: 3\n")
    assert cli.main(["repro", "--config", str(bad)]) == 2
    bad.write_text("controller: [unclosed\n")
    assert cli.main(["repro", "--config", str(bad)]) == 2


# The whole run's ISE (x, y, z, φ, θ, ψ) and IADU (U, τ_φ, τ_θ, τ_ψ) of ``fc-companion repro``, as
# recorded when the in-process flights' tick moved into numba kernels (control/mpfismc_compiled.py,
# every command the same to the bit: tests/test_mpfismc.py). A wrong coefficient or index moves them
# by far more than 1e-9 (k_I,y for k_I,z in s_z: 3 of 3 fail); a sum merely reassociated does not. A
# controller changed on purpose moves them too: then re-record them here.
PINNED = {
    "mpfismc_bl": (
        (0.26994155854396357, 0.06076089009078843, 0.1506217614643408,
         0.1034660457158426, 0.008715266191600096, 0.024309064067588527),
        (28.831280845176316, 10.775403057908079, 10.330417561156693, 0.026514500871342266)),
    "mpfismc_bl_plus": (
        (0.12724995604209033, 0.05581717218445109, 0.13217050463884844,
         0.009538945655997097, 0.04392010021760798, 0.004796410052916148),
        (15.491302161873477, 4.705353511463272, 5.026530251145293, 0.13482883751624064)),
    "ismc_bl_kmax": (
        (0.15969775337412118, 0.06334144550815841, 0.09282265696427845,
         0.1540329944245645, 0.004981699686249406, 0.01581655721383962),
        (30.724934835594176, 10.869968357264291, 10.71661554858959, 0.009223519862066059)),
}


@pytest.mark.parametrize("name", sorted(PINNED))
def test_the_paper_scenario_flies_as_recorded(scenario, name):
    w = summarize(scenario, fly(scenario, name))["whole_run"]
    ise, iadu = PINNED[name]
    assert [w["ise"][c] for c in ("x", "y", "z", "phi", "theta", "psi")] == pytest.approx(ise, rel=1e-9, abs=1e-12)
    assert [w["iadu"][c] for c in ("U", "tau_phi", "tau_theta", "tau_psi")] == pytest.approx(iadu, rel=1e-9, abs=1e-12)
