"""Fly quadsim's Gymnasium environments with a random and a scripted policy (seconds, no learning
library): the single environment, then a vector of them.

    python examples/gym_random_policy.py

A learning library plugs in where the policies are (the spaces are Gymnasium's Box spaces).
"""

from __future__ import annotations

import gymnasium
import numpy as np

import quadsim  # noqa: F401 - registers quadsim/Hover-v0 and quadsim/FaultRecovery-v0


def altitude_hold(obs: np.ndarray, hover: np.ndarray) -> np.ndarray:
    """A scripted policy: the hover trim plus a PD term on the NED altitude error.
    obs = [U V W P Q R X Y Z phi theta psi | X_ref Y_ref Z_ref psi_ref]."""
    z_error, w = obs[..., 8] - obs[..., 14], obs[..., 2]
    return hover + (20.0 * z_error + 5.0 * w)[..., None]


def episode(env: gymnasium.Env, policy, seed: int) -> tuple[float, int, bool, dict]:
    obs, info = env.reset(seed=seed)
    total, steps = 0.0, 0
    while True:
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        total, steps = total + reward, steps + 1
        if terminated or truncated:
            return total, steps, terminated, info


def main() -> None:
    env = gymnasium.make("quadsim/FaultRecovery-v0", time_limit=3.0, onset=(1.0, 2.0))
    hover = env.unwrapped.hover_command
    rng = np.random.default_rng(0)
    for name, policy in (("random", lambda obs: env.action_space.sample()),
                         ("altitude hold", lambda obs: altitude_hold(obs, hover))):
        env.action_space.seed(0)
        ret, steps, lost, info = episode(env, policy, seed=int(rng.integers(1000)))
        print(f"{name:13s}: {info['faults'][0]:34s} return {ret:8.2f} over {steps} steps "
              f"({info['time']:.2f} s), {'lost' if lost else 'time limit'}, "
              f"final error {info['position_error']:.3f} m")
    env.close()

    envs = gymnasium.make_vec("quadsim/Hover-v0", num_envs=4, vectorization_mode="vector_entry_point",
                              time_limit=1.0)
    obs, _ = envs.reset(seed=0)
    returns = np.zeros(envs.num_envs)
    for _ in range(100):  # one episode each: 100 steps of 0.01 s
        obs, reward, terminated, truncated, _ = envs.step(altitude_hold(obs, hover))
        returns += reward
    print(f"vector env: {envs.num_envs} vehicles x {envs.physics_steps_per_step} physics steps per step, "
          f"returns {np.round(returns, 2).tolist()}, all truncated: {bool(truncated.all())}")
    envs.close()


if __name__ == "__main__":
    main()
