"""Command line: train the Pong DQN for a wall-clock budget and save checkpoints.

`python -m benchmarks.pong.train_dqn --out DIR --seconds 120` trains R runs at once
(`train_runs`, one per learning rate), then plays `--eval-games` greedy games with each run
and writes `DIR/dqn_run<i>.msgpack` (float16 parameters), `DIR/dqn_history.npz` (per-update
metrics `[U, R]`) and `DIR/dqn_eval.json` (scores, timings, device).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks.pong._dqn import DQNConfig, QNetwork, greedy_actions, save_dqn, train_runs
from benchmarks.pong._play import play, random_policy
from jaxabs.perceptor.envs.pong import Pong


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", required=True)
    ap.add_argument("--seconds", type=float, default=120.0)
    ap.add_argument("--max-updates", type=int, default=200_000)
    ap.add_argument("--chunk", type=int, default=2000)
    ap.add_argument("--lrs", default="2.5e-4,5e-4,2.5e-4,5e-4")
    ap.add_argument("--num-envs", type=int, default=32)
    ap.add_argument("--batch", type=int, default=128)
    ap.add_argument("--eps-steps", type=int, default=20_000)
    ap.add_argument("--eval-games", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    env = Pong()
    cfg = DQNConfig(num_envs=args.num_envs, batch_size=args.batch, eps_steps=args.eps_steps)
    lrs = [float(v) for v in args.lrs.split(",")]
    key = jax.random.key(args.seed)
    state, h1 = train_runs(env, cfg, key=key, learning_rates=jnp.asarray(lrs),
                           num_updates=args.chunk, chunk_size=args.chunk, verbose=False)
    t_first = time.perf_counter() - t0
    t1 = time.perf_counter()
    state, h2 = train_runs(env, cfg, key=key, learning_rates=None, num_updates=args.chunk,
                           chunk_size=args.chunk, verbose=False, state=state,
                           start_step=args.chunk)
    t_chunk = time.perf_counter() - t1
    left = args.seconds - (time.perf_counter() - t0)
    n_more = int(max(0, min(left / t_chunk, (args.max_updates - 2 * args.chunk) / args.chunk)))
    print(f"first chunk (compile+run) {t_first:.1f}s, chunk {t_chunk:.2f}s, {n_more} more",
          flush=True)
    hists = [h1, h2]
    if n_more:
        state, h3 = train_runs(env, cfg, key=key, learning_rates=None,
                               num_updates=n_more * args.chunk, chunk_size=args.chunk,
                               verbose=False, state=state, start_step=2 * args.chunk)
        hists.append(h3)
    hist = {k: np.concatenate([h[k] for h in hists]) for k in hists[0]}
    train_s = time.perf_counter() - t0
    updates = int(hist["loss"].shape[0])
    np.savez_compressed(out / "dqn_history.npz", **hist)
    network = QNetwork(features=tuple(cfg.features), hidden=cfg.hidden)
    evals = []
    for r in range(len(lrs)):
        params = jax.tree_util.tree_map(lambda x, r=r: x[r], state.params)
        save_dqn(out / f"dqn_run{r}.msgpack", params, cfg, step=updates)
        pol = lambda k, obs, p=params: greedy_actions(network, p, obs)  # noqa: E731
        res = play(env, pol, key=jax.random.key(100 + r), num_games=args.eval_games)
        sc = np.asarray(res.score)
        evals.append({"run": r, "lr": lrs[r], "mean": float(sc.mean()),
                      "sem": float(sc.std() / np.sqrt(sc.size)),
                      "mean_steps": float(np.asarray(res.steps).mean())})
        print(evals[-1], flush=True)
    rnd = np.asarray(play(env, random_policy, key=jax.random.key(7),
                          num_games=args.eval_games).score)
    info = {"device": jax.devices()[0].device_kind, "updates": updates,
            "env_steps_per_run": updates * cfg.num_envs, "train_s": train_s,
            "first_chunk_s": t_first, "chunk_s": t_chunk, "chunk": args.chunk,
            "config": {k: str(v) for k, v in vars(cfg).items()}, "evals": evals,
            "random_mean": float(rnd.mean()), "total_s": time.perf_counter() - t0}
    (out / "dqn_eval.json").write_text(json.dumps(info, indent=1))
    print(json.dumps(info), flush=True)


if __name__ == "__main__":
    main()
