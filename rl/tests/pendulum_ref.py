"""Reference stepper for ward-rl's Pendulum-v1 cross-check.

Reads {"episodes": [{"th": f, "thdot": f, "actions": [f, ...]}, ...]} on stdin, runs each
through gymnasium's own Pendulum-v1 (reset, then env.unwrapped.state = [th, thdot], then the
fixed actions) and writes {"gymnasium": version, "episodes": [{"obs", "rewards",
"terminated", "truncated", "state"}]} on stdout.
"""
import json
import sys
import warnings

import gymnasium as gym
import numpy as np

warnings.filterwarnings("ignore")


def main():
    req = json.load(sys.stdin)
    env = gym.make("Pendulum-v1")
    out = []
    for k, ep in enumerate(req["episodes"]):
        env.reset(seed=k)
        env.unwrapped.state = np.array([ep["th"], ep["thdot"]])
        rec = {"obs": [], "rewards": [], "terminated": [], "truncated": [], "state": []}
        for u in ep["actions"]:
            obs, r, term, trunc, _ = env.step(np.array([u], dtype=np.float64))
            rec["obs"].append([float(x) for x in obs])
            rec["rewards"].append(float(r))
            rec["terminated"].append(bool(term))
            rec["truncated"].append(bool(trunc))
            rec["state"].append([float(x) for x in env.unwrapped.state])
        out.append(rec)
    json.dump({"gymnasium": gym.__version__, "episodes": out}, sys.stdout)


if __name__ == "__main__":
    main()
