"""Stable-Baselines3 DDPG update rate, one thread, the paper's 40/60 networks.

Two figures, so the comparison with `ward-rl` is like for like:
* `sb3_updates_per_s`: pure gradient updates (`model.train(gradient_steps=N)`)
  on a filled replay buffer, what `bench_learner` times for ward-rl;
* `sb3_learn_steps_per_s`: `model.learn()` on Pendulum-v1 with one update per
  environment step (train_freq=1, gradient_steps=1), SB3's usual loop.

usage: python sb3_ddpg.py [batch] [obs_dim]
"""
import sys
import time

import numpy as np
import torch
import gymnasium as gym
from gymnasium import spaces
from stable_baselines3 import DDPG

torch.set_num_threads(1)
torch.set_num_interop_threads(1)

batch = int(sys.argv[1]) if len(sys.argv) > 1 else 256
obs_dim = int(sys.argv[2]) if len(sys.argv) > 2 else 13


class Robot(gym.Env):
    """A stand-in with the robot's observation and action sizes (the update's cost
    depends only on the shapes)."""

    observation_space = spaces.Box(-1.0, 1.0, (obs_dim,), np.float32)
    action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        return self.observation_space.sample(), {}

    def step(self, a):
        return self.observation_space.sample(), -float(np.abs(a).sum()), False, False, {}


kw = dict(net_arch=dict(pi=[40, 40], qf=[60, 60]))
model = DDPG("MlpPolicy", Robot(), batch_size=batch, learning_starts=0,
             policy_kwargs=kw, buffer_size=50_000, device="cpu", seed=0, verbose=0)
# Fill the buffer without training, then time pure updates.
model.learning_starts = 10_000_000
model.learn(total_timesteps=5_000)
model.learning_starts = 0
model.train(gradient_steps=50, batch_size=batch)
n = 2000
t0 = time.perf_counter()
model.train(gradient_steps=n, batch_size=batch)
ups = n / (time.perf_counter() - t0)
print(f"sb3_updates_per_s {ups:.0f}")

pend = DDPG("MlpPolicy", gym.make("Pendulum-v1"), batch_size=batch, learning_starts=1000,
            train_freq=1, gradient_steps=1, policy_kwargs=dict(net_arch=dict(pi=[40, 40], qf=[60, 60])),
            device="cpu", seed=0, verbose=0)
pend.learn(total_timesteps=1_000)
steps = 3_000
t0 = time.perf_counter()
pend.learn(total_timesteps=steps, reset_num_timesteps=False)
sps = steps / (time.perf_counter() - t0)
print(f"sb3_learn_steps_per_s {sps:.0f}")
print(f"torch {torch.__version__} threads {torch.get_num_threads()}")
