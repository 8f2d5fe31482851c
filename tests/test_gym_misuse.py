"""The Gymnasium environments used wrongly, as a new user does (issue 25's surfaces): copies and
pickles, steps after close, reset options and seeds they do not take, FaultRecovery-v0 in a
short episode, randomisations that draw nothing, and Gymnasium 1.x's other autoreset modes.
Each case was a crash from deep inside, a silently wrong environment or a silent no-op before.
Default plant only (the kernels and lockstep modules the rest of the suite compiles)."""

from __future__ import annotations

import copy
import pickle

import gymnasium
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv

import quadsim  # noqa: F401 - registers the ids
from quadsim.errors import ConfigError
from quadsim.rl.gym import QuadsimEnv


def _vec(n: int, **kw):
    return gymnasium.make_vec("quadsim/Hover-v0", num_envs=n, vectorization_mode="vector_entry_point", **kw)


def test_an_env_refuses_to_be_copied_or_pickled_instead_of_copying_itself_broken():
    """copy.deepcopy used to return an environment that raised AttributeError ('QuadrotorPhysics'
    has no 'vehicle') at its first step; pickle failed on a local function's name."""
    env = QuadsimEnv(time_limit=0.05)
    env.reset(seed=0)
    for how in (copy.deepcopy, copy.copy, pickle.dumps):
        with pytest.raises(TypeError, match="cannot be pickled or copied .* make another with the same arguments"):
            how(env)
    envs = _vec(2, time_limit=0.05)
    with pytest.raises(TypeError, match="QuadsimVectorEnv cannot be pickled or copied"):
        pickle.dumps(envs)


def test_step_after_close_asks_for_a_reset_and_a_reset_reopens():
    """close() restores the vehicle's unfaulted model; stepping on used to fly the rest of the
    episode on it, as if nothing had happened."""
    env = QuadsimEnv(faults=["invert:rotor=1,factor=0.5@0.02"], time_limit=0.05)
    obs0, _ = env.reset(seed=0)
    env.step(env.hover_command)
    env.close()
    env.close()  # twice is fine
    with pytest.raises(RuntimeError, match="after close"):
        env.step(env.hover_command)
    obs, _ = env.reset(seed=0)
    assert np.array_equal(obs, obs0)
    envs = _vec(2, time_limit=0.05)
    envs.reset(seed=0)
    envs.close()
    with pytest.raises(RuntimeError, match="after close"):
        envs.step(np.tile(env.hover_command, (2, 1)))
    envs.reset(seed=0)
    assert envs.step(np.tile(env.hover_command, (2, 1)))[0].shape == (2, 16)
    envs.close()  # a reset reopened them: this close closes again (Gymnasium's close runs once)
    with pytest.raises(RuntimeError, match="after close"):
        envs.step(np.tile(env.hover_command, (2, 1)))


def test_reset_options_and_seeds_it_does_not_take_are_refused():
    env = QuadsimEnv(time_limit=0.05)
    with pytest.raises(ConfigError, match=r"reset takes no options \(got \['faults'\]\).*environment's arguments"):
        env.reset(seed=0, options={"faults": ["invert:rotor=1,factor=0.5@0.01"]})  # was ignored
    assert env.reset(seed=0, options={})[1]["faults"] == ()
    envs = _vec(3, time_limit=0.05)
    with pytest.raises(ValueError, match="takes None, a whole number s"):
        envs.reset(seed=1.5)  # was TypeError: 'float' object is not iterable
    with pytest.raises(ValueError, match="takes None, a whole number s"):
        envs.reset(seed="abc")  # was read as three seeds 'a', 'b', 'c'
    envs.reset(seed=[5, 6, 7])
    envs.step(np.tile(env.hover_command, (3, 1)))
    stepped = [e._physics.data.time for e in envs.envs]  # noqa: SLF001 - a reset sets it to 0
    for bad in ([0, 1, -1], [0, 1, 1.5], [0, True, 2]):  # refused before vehicle 0 is touched
        with pytest.raises(ValueError, match="vehicle [12]'s seed must be None or a whole number >= 0"):
            envs.reset(seed=bad)
        assert [e._physics.data.time for e in envs.envs] == stepped > [0.0] * 3  # noqa: SLF001
    with pytest.raises(ValueError, match="takes a dict"):
        envs.reset(seed=0, options=3)
    with pytest.raises(ConfigError, match="reset takes no options"):
        envs.reset(seed=0, options={"faults": []})
    obs, _ = envs.reset(seed=np.array([4, 5, 6]))  # numpy's integers, as Gymnasium's seeding takes none
    assert np.array_equal(obs, envs.reset(seed=[4, 5, 6])[0])


def test_fault_recovery_in_a_short_episode_names_the_default_onset():
    with pytest.raises(ConfigError, match=r"FaultRecovery-v0 draws its fault's onset from \(1.0, 4.0\) s by default, "
                                          r"beyond time_limit = 2 s: give onset="):
        gymnasium.make("quadsim/FaultRecovery-v0", time_limit=2.0)
    env = gymnasium.make("quadsim/FaultRecovery-v0", time_limit=2.0, onset=np.array([0.5, 1.5]))
    assert 0.5 <= float(env.reset(seed=0)[1]["faults"][0].rsplit("@", 1)[1]) <= 1.5


def test_a_vehicle_distribution_that_draws_nothing_is_refused():
    with pytest.raises(ConfigError, match="vehicle_distribution draws nothing"):
        QuadsimEnv(vehicle_distribution={"mass": None, "com": None})
    env = QuadsimEnv(vehicle_distribution={"com": np.array([0.01, 0.0, 0.0])}, time_limit=0.05)
    assert env.reset(seed=0)[1]["faults"][0].startswith("com:dx=")


def _sync(n: int, mode, **kw):
    return SyncVectorEnv([lambda: QuadsimEnv(**kw) for _ in range(n)], autoreset_mode=mode)


def _same(a, b) -> bool:
    """Gymnasium vector infos (nested dicts of arrays) equal key for key and byte for byte."""
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    a, b = np.asarray(a), np.asarray(b)
    if a.dtype == object:
        return a.shape == b.shape and all(_same(x, y) for x, y in zip(a.ravel(), b.ravel(), strict=True))
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def test_same_step_autoreset_is_sync_vector_envs_byte_for_byte():
    """autoreset_mode=SAME_STEP used to be a TypeError naming QuadsimEnv's arguments."""
    kw = dict(time_limit=0.03)
    ours = _vec(2, autoreset_mode=AutoresetMode.SAME_STEP, **kw)
    theirs = _sync(2, AutoresetMode.SAME_STEP, **kw)
    assert ours.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP
    for out in zip(ours.reset(seed=3), theirs.reset(seed=3), strict=True):
        assert _same(*out)
    hover = np.tile(ours.envs[0].hover_command, (2, 1))
    ended = 0
    for _ in range(7):  # 3 steps an episode: two resets within these steps
        a, b = ours.step(hover), theirs.step(hover)
        assert all(_same(x, y) for x, y in zip(a, b, strict=True))
        ended += int(a[3].sum())
        if a[3].any():
            assert "final_obs" in a[4] and np.all(a[4]["time"][a[4]["_final_obs"]] == 0.0)
    assert ended == 4


def test_disabled_autoreset_refuses_a_step_with_an_ended_vehicle_before_anything_moves():
    envs = _vec(2, autoreset_mode="Disabled", time_limit=0.02)
    envs.reset(seed=0)
    hover = np.tile(envs.envs[0].hover_command, (2, 1))
    envs.step(hover)
    assert envs.step(hover)[3].all()
    times = [e._physics.data.time for e in envs.envs]  # noqa: SLF001
    with pytest.raises(RuntimeError, match="vehicle 0's episode has ended and autoreset_mode is DISABLED"):
        envs.step(hover)
    assert [e._physics.data.time for e in envs.envs] == times  # noqa: SLF001
    envs.reset(options={"reset_mask": np.array([True, True])})
    assert not envs.step(hover)[3].any()
    with pytest.raises(ConfigError, match="autoreset_mode must be one of"):
        _vec(2, autoreset_mode="sometimes")


def test_a_long_track_episode_is_checked_in_bounded_memory_and_everywhere():
    """Track-v0 checks that its reference can be flown at every physics step of an episode: all
    at once, time_limit=86400 (allowed) needed ~30 GB and the kernel killed the process, and
    300 s took ~130 MB. In stretches the peak stays a few tens of MB, and a peak late in the
    episode (past the first stretch) is still refused."""
    import tracemalloc

    tracemalloc.start()
    try:
        gymnasium.make("quadsim/Track-v0", reference="circle:radius=1,speed=0.5", time_limit=300.0)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 60e6, peak
    late = "circle:radius=1,speed=20,start=80"  # 400 m/s^2 from 80 s on
    # the message the single check gave: the first step of the worst need, in the second stretch
    with pytest.raises(ConfigError, match=r"reference 'circle' cannot be flown .* at t = 81.999 s"):
        gymnasium.make("quadsim/Track-v0", reference=late, time_limit=100.0)


def test_no_plant_or_sensor_settings_may_be_given_as_none():
    """plant_params=None and sensor_params=None were TypeError ('NoneType' object is not
    iterable) from inside the environment's constructor; a number is still a ConfigError."""
    env = QuadsimEnv(plant_params=None, sensor_params=None, time_limit=0.05)
    assert np.array_equal(env.reset(seed=0)[0], QuadsimEnv(time_limit=0.05).reset(seed=0)[0])
    with pytest.raises(ConfigError, match="plant_params must be a mapping"):
        QuadsimEnv(plant_params=3)


def test_set_attr_sets_each_vehicles_attribute_as_sync_vector_env_does():
    envs = _vec(2, time_limit=0.05)
    envs.set_attr("note", ["a", "b"])
    assert envs.get_attr("note") == ("a", "b")
    envs.set_attr("note", "c")
    assert envs.get_attr("note") == ("c", "c")
    with pytest.raises(ValueError, match="one value per vehicle: 3 for num_envs=2"):
        envs.set_attr("note", [1, 2, 3])
