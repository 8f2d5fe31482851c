"""Multiple-model L1 and M-MRAC on the MuJoCo plant (bidirectional rotors, climb 1 m, 30 s):
the claims of Section 5 and the multiple-model issue."""

from __future__ import annotations

import numpy as np
import pytest

from quadsim.controllers.models import ModelHypothesis, inverted, nominal, pairs_set, paper_set
from quadsim.errors import ConfigError

LOSS = "loe:rotor=1,factor=0.5@13"


def inversion(k: int) -> str:
    return f"invert:rotor={k},factor=0.5@13"


def test_loss_only_never_leaves_the_nominal_model_and_matches_l1(fly):
    s, _ = fly("mm-l1", LOSS)
    s_l1, _ = fly("l1", LOSS)
    assert s["active_model"] == [[0.0, 0]] and s["final_model"] == 0
    assert s["max_position_error_after_fault"] <= s_l1["max_position_error_after_fault"] + 1e-9


@pytest.mark.parametrize("k", [1, 2, 3, 4])
def test_inversion_of_rotor_k_switches_to_model_k_and_recovers(fly, k):
    s, res = fly("mm-l1", inversion(k))
    assert not s["diverged"]
    switches = s["active_model"]
    assert switches[0] == [0.0, 0] and len(switches) == 2, switches
    t_switch, model = switches[1]
    assert model == k and s["final_model"] == k
    assert 13.0 <= t_switch <= 13.2
    assert s["max_position_error_after_fault"] <= 0.25
    assert s["final_position_error"] < 0.05
    # The recovered vehicle drives the inverted rotor backwards at about -2 u_eq (hover LP).
    assert res.u[-1, k - 1] == pytest.approx(-2 * 2.356 * 9.81 / 0.44, rel=1e-3)
    # At the switch the selected model's cost is the lowest of all (Eq. 27).
    i = np.searchsorted(res.t, t_switch)
    assert np.argmin(res.costs[i]) == k


@pytest.mark.parametrize("k", [1, 2, 3, 4])
def test_single_model_controllers_lose_the_vehicle_in_the_same_runs(fly, k):
    for name in ("l1", "mrac"):
        s, _ = fly(name, inversion(k))
        assert s["diverged"] or s["max_position_error_after_fault"] > 1.0, name


def test_mm_mrac_recovers_from_inversion_of_rotor_1(fly):
    s, _ = fly("mm-mrac", inversion(1))
    assert not s["diverged"] and s["final_model"] == 1
    assert s["final_position_error"] < 0.05


def test_no_fault_for_60_s_never_switches(fly):
    s, res = fly("mm-l1", duration=60.0)
    assert s["active_model"] == [[0.0, 0]] and not s["diverged"]
    assert np.all(res.active_model == 0)


@pytest.mark.parametrize("onset", [0.2, 0.5])
def test_inversion_before_the_dwell_time_is_answered(fly, onset):
    """The dwell time separates switches; it does not hold back the first one. A fault sooner
    after take-off than the 1 s dwell is met by a switch to the right model."""
    from quadsim.controllers.adaptive import SwitchingRule

    assert SwitchingRule().dwell == 1.0 > onset
    s, _ = fly("mm-l1", f"invert:rotor=1,factor=0.5@{onset}", duration=8.0)
    assert not s["diverged"] and s["final_position_error"] < 0.05
    (t0, m0), (t_switch, model) = s["active_model"]
    assert (t0, m0, model) == (0.0, 0, 1) and onset < t_switch < 1.0


def test_unidirectional_motors_cannot_survive_the_inversion(fly):
    s, _ = fly("mm-l1", inversion(1), rotor_direction="unidirectional")
    assert not s["hover_feasible"]
    assert s["diverged"] or s["max_position_error_after_fault"] > 1.0


def test_a_user_added_model_needs_no_new_code():
    """Rotors 1 and 2 inverted together: the 11-model set (pairs added as data) picks model
    'rotor 1+2 inverted' and recovers."""
    from quadsim.analysis.metrics import summarise
    from quadsim.scenario import Scenario
    from quadsim.loop.rollout import Rollout

    models = pairs_set()
    target = [h.name for h in models].index("rotor 1+2 inverted")
    res = Rollout(Scenario(controller="mm-l1", faults=("invert:rotor=1@5", "invert:rotor=2@5"), duration=10.0),
                  models=models).run()
    s = summarise(res)
    assert s["final_model"] == target and not s["diverged"]
    assert s["final_position_error"] < 0.05


def test_model_sets_are_data():
    assert [h.name for h in paper_set()] == ["nominal"] + [f"rotor {i} inverted" for i in range(1, 5)]
    np.testing.assert_array_equal(inverted(2, 4).beta, np.diag([1, -1, 1, -1]))
    assert len(pairs_set()) == 11
    assert np.array_equal(nominal().beta, np.eye(4))
    with pytest.raises(ConfigError, match="invertible"):
        ModelHypothesis("bad", np.zeros((4, 4)))


def test_model_set_from_the_command_line(capsys):
    """The same two-rotor case from the CLI: the set is data, given as text."""
    import json

    from quadsim.cli.app import main

    assert main(["run", "--controller", "mm-l1", "--models", "nominal,1,2,3,4,1+2", "--duration", "8",
                 "--fault", "invert:rotor=1@4", "--fault", "invert:rotor=2@4", "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["final_model"] == 5 and not s["diverged"]
    for bad, needle in (("1,2", "must start with 'nominal'"), ("nominal,1+1", "repeats"),
                        ("nominal,x", "rotor numbers"), ("nominal,5", "out of range")):
        assert main(["run", "--controller", "mm-l1", "--models", bad]) == 2
        assert needle in capsys.readouterr().err
    assert main(["run", "--controller", "l1", "--models", "nominal,1"]) == 2
    assert "controller 'l1' takes no option 'models'" in capsys.readouterr().err


def test_torque_inversion_hypothesis_makes_the_faulty_mixing_nominal():
    from quadsim.controllers.models import torque_inverted
    from quadsim.vehicle.model import load_vehicle

    mix = load_vehicle().params.mixing
    for k in (1, 2, 3, 4):
        h = torque_inverted(k, mix)
        faulty = mix.copy()
        faulty[3, k - 1] *= -1
        np.testing.assert_allclose(faulty @ h.beta, mix, atol=1e-15)


def test_torque_only_inversion_needs_a_torque_model(fly):
    """The paper's set has no model for invert-torque: MM-L1 picks a wrong rotor model and is
    lost. With the torque hypotheses added as data it switches to one of them and recovers."""
    s_paper, _ = fly("mm-l1", "invert-torque:rotor=1@13")
    assert s_paper["diverged"]
    s, _ = fly("mm-l1", "invert-torque:rotor=1@13", models="nominal,1,2,3,4,t1,t2,t3,t4")
    assert not s["diverged"] and s["final_model"] >= 5
    assert s["max_position_error_after_fault"] < 0.05 and s["final_position_error"] < 1e-3


# --- switching warm-up on measured states (issue #15) ----------------------------------------

def _switches(res) -> list[tuple[float, int]]:
    am = res.active_model
    return [(float(res.t[i + 1]), int(am[i + 1])) for i in np.flatnonzero(np.diff(am))]


def test_a_warm_up_stops_the_noise_switch_at_take_off_on_mocap_sensing():
    """With the mocap preset at seed 0 the paper's rule switches at the first step: every J_i is
    one step's prediction error, so their ratio is noise (docs/sensing.md). Holding switches for
    a warm-up of 1/c3 = 0.5 s lets the integrals fill: the same flight stays on model 0 until the
    inversion at 1 s, then picks model 1. A fault inside the warm-up is answered at its end."""
    from quadsim.scenario import Scenario
    from quadsim.loop.rollout import Rollout

    def flight(warmup: float, onset: float):
        sc = Scenario(controller="mm-l1", faults=(f"invert:rotor=1,factor=0.5@{onset:g}",), duration=1.6,
                      sensors="mocap", seed=0, controller_params={"switching": {"warmup": warmup}})
        return Rollout(sc).run()

    paper = flight(0.0, 1.0)
    assert _switches(paper)[0] == (pytest.approx(0.001), 4)  # the wrong model, before any fault
    held = flight(0.5, 1.0)
    first = _switches(held)[0]
    assert first[1] == 1 and 1.0 < first[0] < 1.2
    early = flight(0.5, 0.2)
    assert _switches(early)[0] == (pytest.approx(0.5), 1)


def test_switching_tables_from_a_scenario_file_are_checked(tmp_path, capsys):
    from quadsim.controllers.adaptive import SwitchingRule
    from quadsim.controllers.motor_l1 import MOTOR_SWITCHING
    from quadsim.cli.app import main

    # A partial table replaces only its fields, of the controller's own default rule.
    assert SwitchingRule.of({"warmup": 0.5}) == SwitchingRule(warmup=0.5)
    assert SwitchingRule.of((("dwell", 2),), MOTOR_SWITCHING) == SwitchingRule(c3=100.0, dwell=2.0, settle=False)
    for table, words in (("{dwel = 0.5}", "no field 'dwel'"), ("3", "must be a table"),
                         ("{warmup = -1}", "warmup must be a finite number >= 0"),
                         ("{reset_predictor = 1}", "must be true or false")):
        path = tmp_path / "sw.toml"
        path.write_text(f'[controller]\nname = "mm-l1"\nswitching = {table}\n')
        assert main(["run", str(path), "--duration", "0.1"]) == 2
        err = capsys.readouterr().err.strip()
        assert words in err and "\n" not in err and "Traceback" not in err
