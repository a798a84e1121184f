"""What the cart-pole symbols mean (Fig. 26) on the state-observing twin: R^2 after alignment.

Trains perceptors on `pc.envs.CartPoleTwin(observation="state")` (the network sees the true
state, so this measures what the reward makes the symbols mean, not what pixels allow) for
three rules: the thesis's literal eq. 39-41 and the library default through eq. 50's
`sign(-K sigma)`, and the default through the continuous force `u = -K sigma`
(`pc.programs.lqr_force_jax`, `force="continuous"`), whose reward constrains each symbol.
Each perceptor's means on one episode are aligned to the true state (`pc.align_similarity`:
scale and rotation) and R^2 is measured on the other episodes; the untrained perceptor is
the reference an alignment gives for free.

    python -m benchmarks.cartpole_symbols [--iters N] [--seeds N] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import jax
import numpy as np

from jaxabs import perceptor as pc

NAMES = ("x", "x_dot", "theta", "theta_dot")


def _r2(env, program, state, *, episodes: int = 8, length: int = 200) -> dict:
    traj = jax.device_get(jax.jit(lambda p, k: pc.rollout(
        env, program, state.network, state.symbols, p, k, num_episodes=episodes,
        episode_length=length, greedy=True))(state.params, jax.random.key(7)))
    mask = np.asarray(traj.mask) > 0
    truth = np.asarray(traj.true_symbols)
    obs = np.asarray(traj.obs)
    mean = np.asarray(pc.perceive(state, obs.reshape((-1, *obs.shape[2:])))).reshape(
        (*mask.shape, 4))
    e0, held = mask[:, 0], mask.copy()
    held[:, 0] = False
    align = pc.align_similarity(mean[:, 0][e0], truth[:, 0][e0])
    r2 = pc.r2_score(truth[held], align(mean[held]))
    return {**{f"R2_{n}": round(float(v), 3) for n, v in zip(NAMES, r2, strict=True)},
            "greedy_return": float(np.asarray(traj.reward).sum(0).mean())}


def run(iters: int = 200, seeds: int = 3) -> list[dict]:
    rows = []
    params = pc.envs.CartPoleParams(max_steps=200)
    cases = {"thesis (eq. 39-41), sign(-K sigma)": ("discrete", pc.programs.lqr_jax(), True),
             "default, sign(-K sigma)": ("discrete", pc.programs.lqr_jax(), False),
             "default, force u = -K sigma": ("continuous", pc.programs.lqr_force_jax(), False)}
    for name, (force, program, thesis) in cases.items():
        env = pc.envs.CartPoleTwin(params, observation="state", force=force)
        sym = pc.GaussianSymbols(4, std_floor=0.0) if thesis else pc.GaussianSymbols(4)
        common = dict(iterations=iters, episode_length=200, verbose=False)
        cfg = pc.TrainConfig.thesis(**common) if thesis else pc.TrainConfig(**common)
        for seed in range(seeds):
            key = jax.random.key(seed)
            untrained = pc.init(env, sym, key=key, config=cfg)
            state, hist = pc.train(env, program, symbols=sym, key=key, config=cfg)
            row = {"rule": name, "seed": seed, "iterations": iters,
                   "train_return_last10": float(np.mean(hist["mean_return"][-10:])),
                   **_r2(env, program, state),
                   "untrained": _r2(env, program, untrained)}
            print(json.dumps(row), flush=True)
            rows.append(row)
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.cartpole_symbols",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("--iters", type=int, default=200)
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--out", type=Path, default=None, help="JSON file of the rows")
    a = p.parse_args(argv)
    if a.iters < 1 or a.seeds < 1:
        p.error(f"--iters and --seeds must be >= 1, got {a.iters} and {a.seeds}")
    rows = run(a.iters, a.seeds)
    if a.out is not None:
        a.out.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
