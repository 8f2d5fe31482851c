"""quadsim/Track-v0 and the per-episode randomisation of the Gymnasium environments (issue 25
item 3): check_env, the observed errors and the reward against their definitions, the reference
against its closed form, randomised episodes reproducible from their seed and equal to the
episode of fixed arguments given what was drawn, and the two training examples (scripted vs
random, and a cross-entropy search of two gains)."""

from __future__ import annotations

import importlib.util
import math
import warnings
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import quadsim  # noqa: F401 - registers the ids
from quadsim import frames
from quadsim.errors import ConfigError
from quadsim.rl.gym import QuadsimEnv
from quadsim.rl.randomize import DEFAULT_FAULTS, DEFAULT_VEHICLE
from quadsim.rl.track import TRACK_REFERENCES, TrackEnv

CIRCLE = "circle:radius=1,speed=0.5"


def test_track_is_registered_and_passes_check_env():
    assert gymnasium.spec("quadsim/Track-v0").entry_point == "quadsim.rl.track:make_track"
    env = gymnasium.make("quadsim/Track-v0", time_limit=0.3, reference=CIRCLE).unwrapped
    randomised = gymnasium.make("quadsim/Track-v0", time_limit=0.3, fault_distribution={"onset": (0.1, 0.2)},
                                plant_distribution=True, vehicle_distribution=True).unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # its advice: a normalised action space, finite observation bounds
        check_env(env, skip_render_check=True)
        check_env(randomised, skip_render_check=True)  # its reset(seed=) determinism included
    assert env.observation_space.shape == (22,) and env.observation_space.dtype == np.float64


def test_the_dm_control_environment_tracks_the_same_reference_on_the_same_cycle():
    from quadsim.rl.env import make_env

    env = TrackEnv(reference=CIRCLE, time_limit=0.5)
    obs, info = env.reset(seed=2)
    offset_seed, plant_seed = np.random.default_rng(2).integers(0, 2**31 - 1, size=2)
    dm = make_env(reference=CIRCLE, time_limit=0.5, random=int(offset_seed), seed=int(plant_seed))
    ts = dm.reset()
    for k in range(50):
        assert np.array_equal(obs[:16], np.concatenate([ts.observation["state"], ts.observation["reference"]]))
        u = env.hover_command + 4.0 * math.cos(0.2 * k)
        obs, *_ = env.step(u)
        ts = dm.step(u)
    assert ts.last() and ts.reward == pytest.approx(-np.linalg.norm(obs[16:19]), abs=1e-12)


def test_the_observed_errors_the_reward_and_the_circle_follow_their_definitions():
    env = TrackEnv(reference=CIRCLE, time_limit=3.0, velocity_weight=0.2, effort_weight=0.5)
    obs, info = env.reset(seed=3)
    assert info["reference"] == CIRCLE
    start = obs[12:15].copy()  # the reference begins at the hover pose (before the initial offset)
    centre = start - np.array([1.0, 0.0, 0.0])  # the circle's default centre: radius south of the start
    u_max = env.action_space.high
    for k in range(300):
        u = env.hover_command + 2.0 * math.sin(0.1 * k)
        obs, reward, terminated, truncated, info = env.step(u)
        x, r, e_p, e_v = obs[:12], obs[12:16], obs[16:19], obs[19:22]
        # ideal sensors: the observed state is the truth the reward is computed from
        assert np.allclose(e_p, x[frames.POSITION] - r[:3], rtol=0, atol=1e-12)
        v_ned = frames.euler_to_rotation_ned(*x[frames.EULER]) @ x[frames.VELOCITY]
        v_ref = v_ned - e_v
        effort = np.mean(((u - env.hover_command) / u_max) ** 2)
        cost = np.linalg.norm(e_p) + 0.2 * np.linalg.norm(e_v) + 0.5 * effort
        assert reward == pytest.approx(math.exp(-cost), rel=1e-12) and 0 < reward <= 1
        assert np.linalg.norm(r[:2] - centre[:2]) == pytest.approx(1.0, abs=1e-9) and r[2] == start[2]
        assert np.linalg.norm(v_ref) <= 0.5 + 1e-9 and v_ref[2] == 0.0
        assert info["position_error"] == pytest.approx(np.linalg.norm(e_p), abs=1e-12)
        if terminated or truncated:
            break
    assert truncated and not terminated  # 3 s of hover trim with a small wobble stays up
    # after the 2 s ramp the reference moves at its cruise speed along the circle
    assert np.linalg.norm(v_ref) == pytest.approx(0.5, abs=1e-6)


def test_track_draws_its_reference_from_the_set():
    env = TrackEnv(time_limit=0.1)
    drawn = [env.reset(seed=s)[1]["reference"] for s in range(12)]
    assert set(drawn) == set(TRACK_REFERENCES)
    assert drawn == [env.reset(seed=s)[1]["reference"] for s in range(12)]


def _episode(env, seed: int, steps: int) -> tuple[dict, np.ndarray]:
    obs, info = env.reset(seed=seed)
    seen = [obs]
    for k in range(steps):
        obs, _, terminated, truncated, _ = env.step(env.hover_command + 3.0 * math.sin(0.3 * k))
        seen.append(obs)
        if terminated or truncated:
            break
    return info, np.array(seen)


INVERT = {"kinds": {"invert": (0.3, 1.0)}, "onset": (0.1, 0.4)}


def test_a_randomised_inversion_is_reproducible_from_its_seed_and_is_the_fixed_episode_it_names():
    kw = dict(time_limit=0.6, fault_distribution=INVERT, plant="realistic", plant_distribution=True,
              vehicle_distribution=True)
    env = QuadsimEnv(**kw)
    info, first = _episode(env, 5, 60)
    (fault, mass, com), plant = info["faults"], info["plant_params"]
    assert fault.startswith("invert:rotor=") and mass.startswith("mass:factor=") and com.startswith("com:dx=")
    onset = float(fault.rsplit("@", 1)[1])
    assert 0.1 <= onset <= 0.4 and onset == round(onset, 3)  # on the physics step
    assert 0.0 <= plant["delay"] <= 0.004 and round(plant["delay"] / 0.001, 9).is_integer()
    again_info, again = _episode(env, 5, 60)  # the same env after an episode
    fresh_info, fresh = _episode(QuadsimEnv(**kw), 5, 60)
    assert again_info["faults"] == info["faults"] == fresh_info["faults"] and again_info["plant_params"] == plant
    assert np.array_equal(first, again) and np.array_equal(first, fresh)
    # What was drawn flies the same episode through fixed arguments (the same seed gives the same
    # offset and noise: randomisation draws after them), so the draws are what acted.
    fixed_info, fixed = _episode(QuadsimEnv(time_limit=0.6, faults=info["faults"], plant="realistic",
                                            plant_params=plant), 5, 60)
    assert fixed_info["seed"] == info["seed"] and np.array_equal(first, fixed)
    others = {QuadsimEnv(time_limit=0.6, fault_distribution=INVERT).reset(seed=s)[1]["faults"] for s in range(6)}
    assert len(others) == 6  # another seed, another fault


def test_the_draws_stay_in_the_stated_distributions():
    env = QuadsimEnv(time_limit=5.0, fault_distribution=True, vehicle_distribution=True)
    kinds, rotors = set(), set()
    for s in range(40):
        faults = env.reset(seed=s)[1]["faults"]
        fault, mass, com = faults
        head, onset = fault.rsplit("@", 1)
        kind, _, keys = head.partition(":")
        values = dict(kv.split("=") for kv in keys.split(","))
        kinds.add(kind)
        rotors.add(int(values["rotor"]))
        assert DEFAULT_FAULTS["onset"][0] <= float(onset) <= DEFAULT_FAULTS["onset"][1]
        factors = DEFAULT_FAULTS["kinds"][kind]
        assert (factors is None) == ("factor" not in values)
        if factors is not None:
            assert factors[0] <= float(values["factor"]) <= factors[1]
        lo, hi = DEFAULT_VEHICLE["mass"]
        assert lo <= float(mass.split("=")[1].split("@")[0]) <= hi and mass.endswith("@0")
        d = [float(kv.split("=")[1]) for kv in com.split(":")[1].split("@")[0].split(",")]
        assert all(abs(x) <= w for x, w in zip(d, DEFAULT_VEHICLE["com"], strict=True))
    assert kinds == set(DEFAULT_FAULTS["kinds"]) and rotors == {1, 2, 3, 4}
    none = QuadsimEnv(time_limit=5.0, fault_distribution={"probability": 0.0})
    assert all(none.reset(seed=s)[1]["faults"] == () for s in range(5))


def test_bad_distributions_and_references_are_one_line_errors():
    for kwargs, match in ((dict(fault_distribution={"kinds": {"loe": (0.5, 2.0)}}), "loe"),
                          (dict(fault_distribution={"kinds": {"wind": None}}), "not a rotor fault kind"),
                          (dict(fault_distribution={"kinds": {"stuck": (0, 1)}}), "has no factor"),
                          (dict(fault_distribution={"onset": (1.0, 20.0)}), "onset"),
                          (dict(fault_distribution={"rotor": (1,)}), "no field 'rotor'"),
                          (dict(plant_distribution={"rotor_drag": (0, 1)}), "cannot draw 'rotor_drag'"),
                          (dict(plant_distribution={"delay": (0.0002, 0.0004)}), "no whole physics step"),
                          (dict(vehicle_distribution={"mass": (0.0, 1.0)}), "mass"),
                          (dict(vehicle_distribution={"com": (0.1, 0.1)}), "three half-widths")):
        with pytest.raises(ConfigError, match=match):
            QuadsimEnv(time_limit=10.0, **kwargs)
    with pytest.raises(ConfigError, match="reference 'circle'"):
        TrackEnv(reference="circle:radius=-1")
    with pytest.raises(ConfigError, match="climb is Hover-v0"):
        TrackEnv(climb=1.0)


def test_a_reference_the_vehicle_cannot_fly_within_the_episode_is_refused_at_make():
    """The X-pro tilts at most 74.5 deg level (docs/references.md): a 1 m circle at 8 m/s needs
    atan(64 / 9.81) = 81 deg. Refused when its cruise falls inside the episode, as quadsim run
    refuses it; accepted when the episode ends before its start."""
    from quadsim.rl.env import make_env, start_state

    fast = "circle:radius=1,speed=8,start={start}"
    for build in (lambda spec, limit: TrackEnv(reference=[CIRCLE, spec], time_limit=limit),
                  lambda spec, limit: make_env(time_limit=limit, reference=spec)):
        with pytest.raises(ConfigError, match=r"^reference 'circle' cannot be flown by .*tilt of 8\d\.\d deg") as err:
            build(fast.format(start=1), 5.0)
        assert "\n" not in str(err.value)
        build(fast.format(start=6), 5.0)  # its ramp starts after the episode: nothing to refuse
    env = TrackEnv(reference=CIRCLE, time_limit=0.1, initial_offset=0.0)
    obs, _ = env.reset(seed=0)
    assert np.allclose(obs[frames.POSITION], start_state(env._physics)[frames.POSITION], atol=1e-9)


def test_the_example_flies_lqr_better_than_random_and_the_open_loop_trim():
    results = _example("rl_scripted_vs_random").evaluate(seeds=(0,), time_limit=2.5)
    (lqr_return, lqr_lost, lqr_error), = results["lqr"]
    (random_return, random_lost, _), = results["random"]
    (hover_return, _, hover_error), = results["hover trim"]
    assert not lqr_lost and random_lost  # random rotor commands tumble the vehicle
    assert lqr_return > hover_return > random_return
    assert lqr_error < hover_error  # the trim of the nominal mass sinks or climbs a randomised one


def test_a_wind_whose_onset_is_drawn_blows_at_the_drawn_time():
    """The air's components read the wind faults' times when built: an episode whose onset moved
    the wind builds its own, so the episode is the dm_control one of the moved spec (before,
    the air kept the wind's first time: the flights parted at the drawn onset, 0.1 s)."""
    from quadsim.rl.env import make_env

    kw = dict(time_limit=0.3, plant_params={"density": 1.2, "rotor_drag": 0.1})
    env = QuadsimEnv(faults=["wind:vx=5,vy=0,vz=0@0.25"], onset=(0.1, 0.1), **kw)
    obs, info = env.reset(seed=0)
    assert info["faults"] == ("wind:vx=5,vy=0,vz=0@0.1",)
    rng = np.random.default_rng(0)
    rng.uniform(0.1, 0.1)  # the onset's draw, then the seeds
    offset_seed, plant_seed = rng.integers(0, 2**31 - 1, size=2)
    dm = make_env(faults=list(info["faults"]), random=int(offset_seed), seed=int(plant_seed), **kw)
    ts = dm.reset()
    while True:
        assert np.array_equal(obs, np.concatenate([ts.observation["state"], ts.observation["reference"]]))
        if ts.last():
            break
        obs, *_ = env.step(env.hover_command)
        ts = dm.step(env.hover_command)
    assert np.linalg.norm(obs[0:3]) > 0.01  # the wind did push the vehicle


def _example(name: str):
    path = Path(__file__).resolve().parents[1] / "examples" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_cross_entropy_example_learns_an_altitude_hold_that_beats_the_trim():
    gains, history, start, final = _example("rl_cem_altitude").cem(iterations=2, samples=6, seeds=(0,),
                                                                   time_limit=0.8)
    assert final > start  # the trained gains hold the randomised mass better than the trim alone
    assert gains[0] > 0 and gains[1] > 0  # more thrust when below the reference and when sinking (NED down)
