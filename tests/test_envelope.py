"""The robustness envelope (quadsim.report.envelope) and the design beyond the paper (mm-l1-motor).

Structure tests fly short flights; the physics tests fly the realistic preset on the MuJoCo plant
(tau_up 60 ms, tau_down 120 ms, 2 ms delay, rotor inertia), 20 s with the fault at 13 s.
"""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from quadsim import controllers
from quadsim.controllers.adaptive import SwitchingRule
from quadsim.report import envelope, envelope_air
from quadsim.campaign import RECOVERY_TOLERANCE, local_pool
from quadsim.errors import ConfigError
from quadsim.analysis.metrics import summarise
from quadsim.report.paper_runs import paper_runs
from quadsim.scenario import Scenario
from quadsim.loop.rollout import Rollout

INVERSION = "invert:rotor={k},factor=0.5@13"
LOSS = "loe:rotor=1,factor=0.5@13"
#: The paper's detector and switching, and an instant internal motor: mm-l1-motor is then mm-l1.
INSTANT = (("detector", "predictor"), ("motor_delay", 0.0), ("motor_tau_down", 0.0), ("motor_tau_up", 0.0),
           ("rotor_inertia_ratio", 0.0), ("switching", SwitchingRule()))


# ------------------------------------------------------------------------------- the grid


def test_the_default_envelope_is_both_axes_of_the_issue_grid_four_interior_points_and_the_preset():
    assert envelope.MOTOR_TAUS == (0.0, 0.010, 0.020, 0.040, 0.070, 0.100)
    assert envelope.DELAYS == (0.0, 0.005, 0.010, 0.020)
    full = envelope.full_grid()
    assert len(full) == 24 and len(envelope.grid_variants(full)) == 24
    grid = set(envelope.GRID)
    assert len(grid) == len(envelope.GRID) == 13 and grid <= set(full)
    assert {t for t, d in grid if d == 0.0} == set(envelope.MOTOR_TAUS)  # the whole tau axis
    assert {d for t, d in grid if t == 0.0} == set(envelope.DELAYS)  # the whole delay axis
    labels = [label for label, _ in envelope.PLANT_VARIANTS]
    assert len(labels) == 13 + 1 == len(set(labels)) and labels[-1] == "realistic"
    runs = envelope.envelope_runs()
    # 5 controllers: l1, mrac, mm-l1, mm-mrac fly none, a, b; lqr flies none and a.
    assert len(runs) == 14 * (4 * 3 + 2) and len({r.key for r in runs}) == len(runs)
    assert {(r.controller, r.case) for r in runs} == {
        *((c, k) for c in ("l1", "mrac", "mm-l1", "mm-mrac") for k in ("none", "a", "b")), ("lqr", "none"), ("lqr", "a")}
    faults = {r.case: r.scenario.faults for r in runs}
    assert faults == {"none": (), "a": ("loe:rotor=1,factor=0.5@8",), "b": ("invert:rotor=1,factor=0.5@8",)}
    assert {r.scenario.duration for r in runs} == {envelope.DURATION} and envelope.ONSET == 8.0
    # Each plant is what its label says, resolved as the flight resolves it.
    from quadsim.plant.actuators import plant_settings_of

    seen = set()
    for r in runs:
        s = plant_settings_of(r.scenario)
        if r.variant == "realistic":
            assert (s.tau_up, s.tau_down, s.delay, s.rotor_inertia) == (0.06, 0.12, 0.002, 6e-4)
        else:
            assert s.tau_up == s.tau_down and s.rotor_inertia == 0.0
            assert r.variant == f"tau={1000 * s.motor_tau:g}ms,delay={1000 * s.delay:g}ms"
            seen.add((s.motor_tau, s.delay))
    assert seen == grid


def test_a_variant_is_a_label_and_scenario_overrides_that_anyone_can_add():
    sensing = ("mocap", {"plant": "realistic", "sensor_noise": 0.001})
    runs = envelope.envelope_runs([sensing], controller_cases=(("lqr", ("none",)),))
    assert [r.key for r in runs] == ["envelope/mocap/lqr/none"]
    assert runs[0].scenario.sensor_noise == 0.001 and runs[0].scenario.plant == "realistic"
    with pytest.raises(ValueError, match="contains '/'"):
        envelope.envelope_runs([("a/b", {})])


@pytest.fixture(scope="module")
def short_envelope():
    """The envelope on a 2 x 2 grid and the realistic preset, hovering (no climb) 4 s with faults
    at 1.5 s, and the measured-state and air rows on mocap and wind (seed 0), flown on quadsim
    paper's pool machinery (2 workers)."""
    variants = envelope.grid_variants(envelope.full_grid((0.0, 0.04), (0.0, 0.01))) + [("realistic", {"plant": "realistic"})]
    variants = [(label, {**overrides, "climb": 0.0}) for label, overrides in variants]
    air_rows = tuple(replace(v, overrides=(*v.overrides, ("climb", 0.0))) for v in envelope_air.VARIANTS
                     if v.label in ("mocap", "wind + turbulence"))
    with local_pool(2) as pool:
        res = envelope.fly(pool, variants=variants, duration=4.0, onset=1.5, claims=False, designs=(),
                           sensing_air=air_rows, seeds=(0,), on_progress=lambda *p: PROGRESS.append(p))
    return res


#: The short envelope's progress calls (done, total).
PROGRESS: list[tuple[int, int]] = []


def test_progress_is_reported_once_per_flight(short_envelope):
    n = short_envelope.flights
    assert PROGRESS == [(k, n) for k in range(n + 1)]


def test_every_entry_has_exactly_the_contract_keys_and_the_grid_is_complete(short_envelope):
    res = short_envelope
    air = res.sensing_air["entries"]
    assert len(res.entries) == 5 * 14 and len(air) == 2 * len(envelope_air.DESIGNS) * 3
    assert res.flights == 5 * 14 + len(air)
    for e in res.entries:
        assert tuple(e) == envelope.ENTRY_KEYS
        assert e["case"] in ("none", "a", "b") and isinstance(e["recovered"], bool)
        assert e["chatter"] is None or e["chatter"] >= 0.0
    grid = {(e["controller"], e["case"], e["motor_tau"], e["delay"]) for e in res.entries
            if not isinstance(e["motor_tau"], list)}
    assert grid == {(c, k, t, d) for c, ks in envelope.CONTROLLER_CASES for k in ks for t in (0.0, 0.04)
                    for d in (0.0, 0.01)}
    realistic = [e for e in res.entries if isinstance(e["motor_tau"], list)]
    assert len(realistic) == 14 and all(e["motor_tau"] == [0.06, 0.12] and e["delay"] == 0.002 for e in realistic)
    json.dumps(envelope.summary_keys(res), allow_nan=False)  # summary.json stays strict JSON


def test_an_entry_is_what_the_flight_measures(short_envelope):
    """Recovered is the campaign's rule; max_error is the worst error from the fault (from the
    onset for the fault-free flight); the numbers are those of the same flight flown alone."""
    res = short_envelope
    for e in res.entries:  # chatter is None exactly for a lost flight
        assert e["recovered"] == (e["chatter"] is not None and e["final_error"] < RECOVERY_TOLERANCE)
    assert any(e["recovered"] for e in res.entries) and not all(e["recovered"] for e in res.entries)
    run = next(r for r in res.runs if r.variant == "tau=40ms,delay=10ms" and r.controller == "l1" and r.case == "none")
    e = res.entries[res.runs.index(run)]
    result = Rollout(run.scenario).run()
    s = summarise(result)
    assert e["final_error"] == s["final_position_error"] and e["chatter"] == s["command_chatter"]
    assert e["max_error"] == float(result.position_error[result.t >= 1.5].max())
    run_b = next(r for r in res.runs if r.variant == "realistic" and r.controller == "mm-l1" and r.case == "b")
    e_b = res.entries[res.runs.index(run_b)]
    assert e_b["max_error"] == summarise(Rollout(run_b.scenario).run())["max_position_error_after_fault"]


def test_the_figure_and_the_report_section_come_from_the_entries(short_envelope, tmp_path):
    res = short_envelope
    figs = envelope.write_figure(res, tmp_path)
    assert list(figs) == ["envelope.png"] and (tmp_path / "envelope.png").read_bytes()[:4] == b"\x89PNG"
    text = envelope.render_section(res, figs)
    table = envelope.envelope_table(res.entries)
    assert len(table) == 14
    for row in table:
        assert f"| {row['controller']} | {row['case']} | {row['recovered']}/4 |" in text
    assert "![Robustness envelope" in text


def test_the_report_says_plainly_which_claims_survive():
    claims = [{"claim": "(a) L1 recovers", "measured": "x", "reproduced": True, "source": "paper"},
              {"claim": "(b) MM-L1 recovers", "measured": "y", "reproduced": False, "source": "paper"},
              {"claim": "(sweep) z", "measured": "z", "reproduced": False, "source": "extension"}]
    text = "\n".join(envelope._claims_lines(envelope.EnvelopeResults(realistic_claims=claims)))
    assert "**1 of the paper's 2 claims survive**: (a) L1 recovers." in text
    assert "They do not survive: (b) MM-L1 recovers." in text


def test_another_vehicle_gets_no_envelope_and_the_report_says_why():
    res = envelope.fly(pool=None, model="assets/crazyflie2/scene.xml")
    assert res.entries == [] and "X-pro only" in res.skipped
    assert "not flown for --model" in envelope.render_section(res, {})


# ----------------------------------------------------------------- mm-l1-motor, the design


def test_with_an_instant_motor_the_motor_aware_controllers_are_the_papers_bit_for_bit():
    for paper, motor in (("mm-l1", "mm-l1-motor"), ("l1", "l1-motor")):
        a = Rollout(Scenario(controller=paper, faults=("invert:rotor=2,factor=0.5@2",), duration=4.0)).run()
        options = INSTANT if motor == "mm-l1-motor" else INSTANT[1:5]
        b = Rollout(Scenario(controller=motor, faults=("invert:rotor=2,factor=0.5@2",), duration=4.0,
                             controller_params=options)).run()
        np.testing.assert_array_equal(a.x, b.x)
        np.testing.assert_array_equal(a.u, b.u)


def test_the_internal_motor_delivers_exactly_what_the_plants_motor_does():
    """m_hat of the controller's motor model equals MuJoCo's ctrl (the rotors' s|s| after the
    delay and the motor law) to rounding at every step of a realistic-preset flight, through the climb and
    an inversion (the fault flips the gear, not what the motor delivers)."""
    ro = Rollout(Scenario(controller="mm-l1-motor", faults=("invert:rotor=1,factor=0.5@3",), duration=4.0,
                          plant="realistic"))
    assert ro.loop_path()[0] == "compiled"
    acts = ro.vehicle.actuator_ids
    gap = []

    def observe(k, t, x, r, u, ctrl):
        gap.append(np.max(np.abs(ctrl.delivered() - ro.plant.data.ctrl[acts])))

    result = ro.run(on_step=observe)
    assert not result.diverged and len(gap) == 4000
    assert max(gap) < 1e-12  # [V^2]: rounding (the plant starts at its hover ctrl, the controller at u_eq)
    # Not trivially: the motors lag the commands by tens of V^2 during the reversal.
    assert np.max(np.abs(result.u[3000:3200, 0] - result.thrust[3000:3200, 0] / (-0.5 * 0.11))) > 50.0


@pytest.fixture(scope="module")
def realistic():
    """fly(controller, fault or None, duration=20.0, **options) -> summary at the realistic preset."""
    cache: dict = {}

    def _fly(controller, fault, duration=20.0, **options):
        key = (controller, fault, duration, tuple(sorted(options.items())))
        if key not in cache:
            sc = Scenario(controller=controller, faults=(fault,) if fault else (), duration=duration,
                          plant="realistic", controller_params=tuple(sorted(options.items())))
            cache[key] = summarise(Rollout(sc).run())
        return cache[key]

    return _fly


@pytest.mark.parametrize("rotor", [1, 2, 3, 4])
def test_mm_l1_motor_recovers_the_inversion_of_every_rotor_at_the_realistic_preset(realistic, rotor):
    """Issue #14's goal, on the MuJoCo plant: worst error <= 0.5 m (measured 0.33 m), final
    error < 0.05 m, the right model within 50 ms (measured 16 ms) and no switch after it."""
    s = realistic("mm-l1-motor", INVERSION.format(k=rotor))
    assert not s["diverged"]
    assert s["max_position_error_after_fault"] <= 0.4
    assert s["final_position_error"] < 0.05
    assert s["final_model"] == rotor and s["switch_count"] == 1 and s["first_switch_delay"] <= 0.05
    assert s["command_chatter"] < envelope.CHATTER_LIMIT


def test_the_papers_gains_miss_that_goal_at_the_realistic_preset(realistic):
    """The same flight with the paper's MM-L1: it recovers, but with more than twice the goal's
    worst error, and its fault-free flight limit-cycles."""
    s = realistic("mm-l1", INVERSION.format(k=1))
    assert s["max_position_error_after_fault"] > 1.0
    assert realistic("mm-l1", None)["command_chatter"] > 2.0


def test_mm_l1_motor_flies_the_realistic_preset_without_a_fault_or_a_false_switch(realistic):
    nofault = realistic("mm-l1-motor", None)
    assert not nofault["diverged"] and nofault["switch_count"] == 0
    assert nofault["command_chatter"] < envelope.CHATTER_LIMIT and nofault["final_position_error"] < 1e-3
    loss = realistic("mm-l1-motor", LOSS)
    assert loss["switch_count"] == 0 and loss["final_position_error"] < 0.05
    assert loss["max_position_error_after_fault"] < 0.1


def test_each_change_of_the_design_is_needed(realistic):
    """Without the residual detector (the paper's switching on the motor-aware predictors) the
    switch comes after 80 ms and the worst error exceeds 1 m; without the rotor inertia in the
    internal model the fault-free flight limit-cycles (the rotors' yaw reaction, unpredicted, is
    cancelled at K = 160 through the lag: measured 4.4 V^2/step, 0.09 m)."""
    slow = realistic("mm-l1-motor", INVERSION.format(k=1), detector="predictor", switching=SwitchingRule())
    assert slow["first_switch_delay"] > 0.08 and slow["max_position_error_after_fault"] > 1.0
    no_inertia = realistic("mm-l1-motor", None, rotor_inertia_ratio=0.0)
    assert no_inertia["command_chatter"] > 2.0 and no_inertia["final_position_error"] > 0.05


def test_motor_options_are_checked_with_one_line_errors():
    from quadsim.controllers.design import make_design
    from quadsim.vehicle.analytic import AnalyticModel
    from quadsim.vehicle.model import load_vehicle

    design = make_design(AnalyticModel(load_vehicle(None).params), 1e-3)
    for options, message in (({"motor_tau_up": -0.01}, "motor_tau_up must be a finite number >= 0"),
                             ({"rotor_inertia_ratio": float("nan")}, "rotor_inertia_ratio"),
                             ({"detector": "oracle"}, "detector must be one of predictor, residual")):
        with pytest.raises(ConfigError, match=message):
            controllers.make("mm-l1-motor", design, **options)
    # The delay line holds whole control periods: 2 ms is 2 of them at 1 kHz, none at 100 Hz.
    assert controllers.make("mm-l1-motor", design).delay_steps == 2
    slow = make_design(AnalyticModel(load_vehicle(None).params), 1e-2)
    assert controllers.make("mm-l1-motor", slow).delay_steps == 0


# --- measured states and air (issue #15 item 4) ----------------------------------------------


def test_the_sensing_and_air_rows_fly_each_design_on_each_variant_and_seed():
    runs = envelope_air.air_runs()
    n = len(envelope_air.VARIANTS) * len(envelope_air.DESIGNS) * 3 * len(envelope_air.SEEDS)
    assert len(runs) == n == len({a.run.key for a in runs}) == len({a.run.scenario for a in runs})
    wind = [a.run.scenario for a in runs if a.run.variant == "wind + turbulence"]
    assert all(sc.faults[:2] == envelope_air.WIND_FAULTS and sc.sensors == "ideal"
               and dict(sc.plant_params) == {"density": 1.204, "rotor_drag": 0.138} for sc in wind)
    mocap_b = [a for a in runs if a.run.variant == "mocap" and a.run.case == "b"]
    assert {a.run.scenario.faults for a in mocap_b} == {("invert:rotor=1,factor=0.5@8",)}
    assert {a.seed for a in mocap_b} == set(envelope_air.SEEDS)
    claims = envelope_air.claim_runs()
    assert len(claims) == len(envelope_air.VARIANTS) * len(paper_runs())


def test_a_sensing_and_air_entry_is_what_its_flight_measures(short_envelope):
    """Entries carry exactly their keys; a wind flight measures "after the fault" from the rotor
    fault, not from the wind at take-off; the numbers are those of the same flight flown alone."""
    res = short_envelope
    entries = res.sensing_air["entries"]
    assert all(tuple(e) == envelope_air.ENTRY_KEYS for e in entries)
    e = next(e for e in entries if e["variant"] == "wind + turbulence" and e["controller"] == "mm-l1"
             and e["options"] == "" and e["case"] == "b")
    sc = replace(Scenario(controller="mm-l1", faults=(*envelope_air.WIND_FAULTS, "invert:rotor=1,factor=0.5@1.5"),
                          duration=4.0, seed=0, climb=0.0), plant_params=envelope_air.AIR)
    result = Rollout(sc).run()
    s = summarise(result)
    assert e["max_error"] == s["max_position_error_after_fault"] == float(result.position_error[result.t >= 1.5].max())
    assert e["final_error"] == s["final_position_error"] and e["final_model"] == s["final_model"]
    assert s["first_switch_delay"] is None or s["first_switch_delay"] < 1.0  # from 1.5 s, not from 0
    text = "\n".join(envelope_air.render(res.sensing_air, [], None))
    for label in ("mocap", "wind + turbulence"):
        for ctrl, _, shown in envelope_air.DESIGNS:
            assert f"| {label} | `{ctrl}`{' (' + shown + ')' if shown else ''} |" in text
    json.dumps(envelope.summary_keys(res)["envelope_sensing_air"], allow_nan=False)


def test_the_survival_table_puts_each_variants_claims_in_its_column():
    def claims(*ok):
        return [{"claim": f"c{i}", "measured": "m", "reproduced": v, "source": "paper"} for i, v in enumerate(ok)]

    data = {"entries": [{"variant": "gnss", "controller": "l1", "options": "", "case": c, "seed": 0,
                         "recovered": False, "max_error": 0.3, "final_error": 0.14, "chatter": 5.0,
                         "final_model": None, "first_switch_delay": None} for c in ("none", "a", "b")],
            "variants": {"gnss": {"runs": {}, "claims": claims(False, True)}}}
    text = "\n".join(envelope_air.render(data, claims(True, False), claims(True, True)))
    assert "| c0 | paper | yes | yes | **no** |" in text and "| c1 | paper | yes | **no** | yes |" in text
    assert "- **gnss**: 1 of the paper's 2 claims hold." in text
    assert "| gnss | `l1` | 0/4 rec." not in text and "| gnss | `l1` | 0/1 rec.; 0.3 / 0.14 m |" in text
