"""The vector environment (quadsim.rl.vector): N vehicles stepped together are N single
environments stepped with the same seeds and actions, with Gymnasium 1.x's next-step autoreset;
and the checks gymnasium's check_env makes of a single env, made of the vector env (gymnasium
has no vector check_env): spaces, dtypes, shapes, determinism by seed."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, VectorEnv

import quadsim  # noqa: F401 - registers the ids
from quadsim.rl.vector import QuadsimVectorEnv

N = 4
#: Short episodes, so that 24 steps cross two autoresets: the inversion's onset drawn per episode
#: (the batched path's single mj_step call, and the cycle's steps around the onset), and the
#: mocap sensing (components every physics step: the cycle's path).
CONFIGS = {
    "FaultRecovery-v0": dict(time_limit=0.2, onset=(0.02, 0.15)),
    "Hover-v0 mocap": dict(time_limit=0.04, sensors="mocap"),
    "Track-v0": dict(time_limit=0.05),  # its own reward, observation and info; the effort term
}


def _make(name: str, vector: bool, **kw):
    env_id = "quadsim/" + name.split()[0]
    if vector:
        return gymnasium.make_vec(env_id, num_envs=N, vectorization_mode="vector_entry_point", **kw)
    return gymnasium.make(env_id, disable_env_checker=True, **kw).unwrapped


def _actions(envs, steps: int) -> np.ndarray:
    """Random actions about the hover trim; the last vehicle's rotors 1-2 full and 3-4 at their
    least, which rolls it over within 0.15 s (a termination)."""
    rng = np.random.default_rng(7)
    lo, hi = envs.single_action_space.low, envs.single_action_space.high
    trim = envs.envs[0].hover_command
    out = np.clip(trim + rng.normal(size=(steps, N, 4)) * 0.05 * (hi - lo), lo, hi)
    out[:, N - 1] = np.concatenate([hi[:2], lo[2:]])
    return out


def _single_runs(name: str, kw: dict, actions: np.ndarray, seed: int):
    """Each vehicle's single environment, stepped as a next-step autoreset vector env steps it."""
    out = []
    for i in range(N):
        env = _make(name, False, **kw)
        obs, info = env.reset(seed=seed + i)
        rows, ended = [(obs, 0.0, False, False, info)], False
        for a in actions[:, i]:
            if ended:
                obs, info = env.reset()
                rows.append((obs, 0.0, False, False, info))
                ended = False
            else:
                obs, r, te, tr, info = env.step(a)
                rows.append((obs, r, te, tr, info))
                ended = te or tr
        out.append(rows)
    return out


@pytest.mark.parametrize("name", list(CONFIGS))
def test_the_vector_env_is_n_single_envs_with_next_step_autoreset(name, monkeypatch):
    from quadsim.loop import lockstep

    kw = CONFIGS[name]
    envs = _make(name, True, **kw)
    assert isinstance(envs, QuadsimVectorEnv) and isinstance(envs, VectorEnv)
    actions = _actions(envs, 24 if name == "FaultRecovery-v0" else 10)
    single = _single_runs(name, kw, actions, seed=11)
    compiled = []  # the vehicles each compiled lockstep call stepped
    group = lockstep.step_group
    monkeypatch.setattr(lockstep, "step_group", lambda slots, *args: (compiled.append(len(slots)),
                                                                        group(slots, *args))[1])
    obs, infos = envs.reset(seed=11)
    got = [(obs, np.zeros(N), np.zeros(N, bool), np.zeros(N, bool), infos)]
    for a in actions:
        got.append(envs.step(a))
    # The compiled lockstep took most vehicle-steps (one call a step, several vehicles a call);
    # the Python cycle took the steps with an event inside, and resets are not steps.
    assert len(compiled) <= len(actions) and max(compiled) == N and sum(compiled) >= 0.6 * N * len(actions)
    resets = terminations = 0
    for k, (obs, rew, te, tr, infos) in enumerate(got):
        for i in range(N):
            s_obs, s_rew, s_te, s_tr, s_info = single[i][k]
            assert obs[i].tobytes() == s_obs.tobytes(), (k, i)
            assert (rew[i], te[i], tr[i]) == (s_rew, s_te, s_tr), (k, i)
            for key, value in s_info.items():
                assert infos["_" + key][i], key
                want = np.asarray(value)
                assert np.asarray(infos[key][i]).tobytes() == want.tobytes() or infos[key][i] == value, (k, i, key)
            resets += k > 0 and s_info["time"] == 0.0
        terminations += int(te.sum())
    assert resets >= N and terminations >= (name == "FaultRecovery-v0")  # autoresets crossed, a vehicle lost
    envs.close()


def test_the_fast_path_is_taken_where_nothing_acts_per_step():
    envs = gymnasium.make_vec("quadsim/FaultRecovery-v0", num_envs=1, vectorization_mode="vector_entry_point",
                              time_limit=0.2, onset=(0.105, 0.105))
    envs.reset(seed=0)
    env = envs.envs[0]
    steps = env._task.plant_steps  # noqa: SLF001
    calls = []
    original = steps.step
    steps.step = lambda physics: (calls.append(steps.k), original(physics))
    for _ in range(20):
        envs.step(env.hover_command[None, :])
    # Only the step whose window holds the onset (physics step 105) runs the cycle step by step
    # (an event due at a step's first physics step runs at the observation that ends the last).
    assert calls == list(range(100, 110))


def test_the_fast_path_gives_the_cycles_bytes():
    """One mj_step(model, data, n) call for a step where nothing acts per physics step is the
    same as n rounds of the cycle: the same episode with step_many forced onto the cycle."""
    def episode(force_cycle: bool):
        env = gymnasium.make("quadsim/FaultRecovery-v0", disable_env_checker=True, time_limit=0.3,
                             onset=(0.125, 0.125)).unwrapped
        obs, _ = env.reset(seed=5)
        rows = [obs]
        for k in range(30):
            steps = env._task.plant_steps  # noqa: SLF001
            if force_cycle:
                steps.step_many = lambda physics, n, s=steps: [s.step(physics) for _ in range(n)]
            rows.append(env.step(env.hover_command + 20.0 * np.sin(k + np.arange(4)))[0])
        return np.array(rows)

    assert episode(False).tobytes() == episode(True).tobytes()


def test_spaces_dtypes_shapes_and_metadata():
    envs = gymnasium.make_vec("quadsim/Hover-v0", num_envs=N, vectorization_mode="vector_entry_point", time_limit=0.05)
    assert envs.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert envs.num_envs == N and envs.physics_steps_per_step == 10
    single = gymnasium.make("quadsim/Hover-v0", disable_env_checker=True).unwrapped
    assert envs.single_observation_space == single.observation_space
    assert envs.single_action_space == single.action_space
    assert envs.observation_space.shape == (N, 16) and envs.action_space.shape == (N, 4)
    assert envs.observation_space.dtype == envs.action_space.dtype == np.float64
    obs, infos = envs.reset(seed=0)
    assert obs.dtype == np.float64 and obs in envs.observation_space
    assert set(infos) >= {"time", "_time", "position_error", "seed", "faults"} and infos["time"].shape == (N,)
    obs, rew, te, tr, infos = envs.step(envs.action_space.sample())
    assert obs.shape == (N, 16) and rew.shape == te.shape == tr.shape == (N,)
    assert rew.dtype == np.float64 and te.dtype == tr.dtype == np.bool_
    assert obs in envs.observation_space


def test_the_same_seed_gives_the_same_episodes_and_another_seed_others():
    def run(seed):
        envs = gymnasium.make_vec("quadsim/FaultRecovery-v0", num_envs=2, vectorization_mode="vector_entry_point",
                                  time_limit=0.05, onset=(0.01, 0.04))
        obs, infos = envs.reset(seed=seed)
        rows = [obs]
        for _ in range(5):
            rows.append(envs.step(np.tile(envs.envs[0].hover_command, (2, 1)))[0])
        return np.array(rows), list(infos["faults"])

    a, b, c = run(3), run(3), run(4)
    assert a[0].tobytes() == b[0].tobytes() and a[1] == b[1]
    assert a[0].tobytes() != c[0].tobytes() and a[1] != c[1]


def test_reset_mask_and_bad_actions():
    envs = gymnasium.make_vec("quadsim/Hover-v0", num_envs=3, vectorization_mode="vector_entry_point", time_limit=0.05)
    with pytest.raises(RuntimeError, match="reset"):
        envs.step(np.zeros((3, 4)))
    envs.reset(seed=0)
    hover = np.tile(envs.envs[0].hover_command, (3, 1))
    envs.step(hover)
    times = [e._physics.data.time for e in envs.envs]  # noqa: SLF001
    bad = hover.copy()
    bad[1, 2] = np.nan
    with pytest.raises(ValueError, match="vehicle 1: action must be"):
        envs.step(bad)
    with pytest.raises(ValueError, match=r"shape \(3, 4\)"):
        envs.step(hover[:2])
    assert [e._physics.data.time for e in envs.envs] == times  # noqa: SLF001 - nothing moved
    obs, infos = envs.reset(options={"reset_mask": np.array([False, True, False])})
    assert list(infos["_time"]) == [False, True, False] and infos["time"][1] == 0.0
    assert [e._physics.data.time for e in envs.envs] == [times[0], 0.0, times[2]]  # noqa: SLF001
    with pytest.raises(ValueError, match="one seed per vehicle"):
        envs.reset(seed=[1, 2])
