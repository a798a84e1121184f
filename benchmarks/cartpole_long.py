"""Cart-pole from pixels at the thesis's length, resumable in wall-budgeted pieces (Fig. 25-26).

Phases, each `method x seed` (3000 iterations x 3 seeds at the thesis's 32 episodes x
200 rendered steps by default), every one with the same network, batch and env-step
budget:

- `thesis`: the literal eq. 39-41 (`pc.TrainConfig.thesis()`, `GaussianSymbols(4,
  std_floor=0)`) through the LQR program (eq. 50);
- `default`: the library's default rule through the same program;
- `pg`: policy gradients (the program replaced by a learnt softmax over the two actions);
- `ppo`: PPO from pixels (`pc.train_ppo`);
- `force`: the default rule through the continuous LQR law `u = -K sigma`
  (`pc.programs.lqr_force_jax`, `CartPoleTwin(force="continuous")`), whose reward
  constrains every symbol rather than only `sign(-K sigma)`.

Each phase keeps its newest checkpoint and a per-iteration curve in `DIR/<phase>/`; the
same command resumes where the last one stopped. Every call writes `DIR/summary.json`
(iterations done, env steps to 195 and 199, final return, R^2 of the aligned symbols
against the true state, Fig. 26) and `DIR/curves.png` (mean and min-max band over seeds
against env steps), for however far the runs got.

    python -m benchmarks.cartpole_long DIR [--quick] [--iters N] [--seeds N] [--first-seed S]
        [--methods thesis,default,pg,ppo,force] [--budget-s S] [--episodes N] [--length T]
        [--summary-only] [--set key=value ...]

`--set` takes the sizes below (`SETTINGS`: episodes, length, feat, hidden), quick and full
defaults as for `python -m benchmarks SUITE --set`; `--episodes` / `--length` are the same
as `--set episodes=N` / `--set length=T`.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import jax
import numpy as np

from benchmarks._settings import Setting, parse_assignments, resolve
from benchmarks.gridworld_long import _OutOfTime, _read_curve, _write_curve
from jaxabs import perceptor as pc

METHODS = ("thesis", "default", "pg", "ppo", "force")
_NAMES = ["x", "x_dot", "theta", "theta_dot"]


SETTINGS = {
    "episodes": Setting(16, 32, "episodes per iteration"),
    "length": Setting(100, 200, "steps per episode"),
    "feat": Setting("8,16,16", "16,32,32", "comma list of CNN features"),
    "hidden": Setting(64, 256, "hidden units"),
}


def _sizes(quick: bool, episodes: int | None, length: int | None, items=()) -> dict:
    """The run's sizes: the mode's `SETTINGS` defaults, `--set` items, then `--episodes` and
    `--length` (ValueError on an unknown key or a bad value)."""
    s = dict(resolve("cartpole_long", SETTINGS, quick=quick, overrides=parse_assignments(items)))
    s["episodes"] = episodes or s["episodes"]
    s["length"] = length or s["length"]
    try:
        s["feat"] = tuple(int(f) for f in s["feat"].split(","))
    except ValueError:
        raise ValueError(f"cartpole_long: setting 'feat' expects a comma list of ints, got "
                         f"{s['feat']!r}.") from None
    for k in ("episodes", "length", "hidden"):
        if s[k] < 1:
            raise ValueError(f"cartpole_long: setting {k!r} must be >= 1, got {s[k]}.")
    return s


def _env(method: str, length: int):
    params = pc.envs.CartPoleParams(max_steps=length)
    return pc.envs.CartPoleTwin(params, force="continuous" if method == "force" else "discrete")


def _train(method: str, s: dict, iters: int, seed: int, ckpt: str, callback):
    """Trains (or, with all iterations done, restores) one phase; returns the state."""
    env = _env(method, s["length"])
    common = dict(iterations=iters, num_episodes=s["episodes"], episode_length=s["length"],
                  conv_features=s["feat"], hidden=s["hidden"], chunk_size=10,
                  checkpoint_dir=ckpt, checkpoint_every=10, verbose=False)
    key = jax.random.key(seed)
    if method == "ppo":
        return pc.train_ppo(env, key=key, config=pc.PPOConfig(**common), callback=callback)[0]
    if method == "thesis":
        return pc.train(env, pc.programs.lqr_jax(), symbols=pc.GaussianSymbols(4, std_floor=0.0),
                        key=key, config=pc.TrainConfig.thesis(**common), callback=callback)[0]
    if method == "pg":
        return pc.train(env, None, symbols=pc.CategoricalSymbols((2,)), key=key,
                        config=pc.TrainConfig(**common), callback=callback)[0]
    program = pc.programs.lqr_force_jax() if method == "force" else pc.programs.lqr_jax()
    return pc.train(env, program, symbols=pc.GaussianSymbols(4), key=key,
                    config=pc.TrainConfig(**common), callback=callback)[0]


def _run_phase(out: Path, name: str, total: int, deadline: float, train_fn):
    d = out / name
    d.mkdir(parents=True, exist_ok=True)
    ckpts = sorted(d.glob("ckpt_*.msgpack"), key=lambda p: int(p.stem.split("_")[1]))
    start = int(ckpts[-1].stem.split("_")[1]) if ckpts else 0
    rows = _read_curve(d / "curve.csv", start)
    offset = float(rows[-1]["wall_s"]) if rows else 0.0
    t0 = time.perf_counter()

    def callback(step, state, metrics):
        n = len(metrics["mean_return"])
        now = time.perf_counter() - t0 + offset
        rows.extend({"iteration": step - n + 1 + j,
                     "mean_return": float(metrics["mean_return"][j]),
                     "mean_length": float(metrics["mean_length"][j]), "wall_s": round(now, 2)}
                    for j in range(n))
        _write_curve(d / "curve.csv", rows)
        if time.perf_counter() > deadline and step < total:
            raise _OutOfTime  # the training loop has just checkpointed this chunk
        for old in sorted(d.glob("ckpt_*.msgpack"), key=lambda p: int(p.stem.split("_")[1]))[:-1]:
            old.unlink()

    print(f"{name}: from iteration {start} to {total}", flush=True)
    try:
        return train_fn(str(d), callback), True
    except _OutOfTime:
        print(f"{name}: wall budget spent at {len(rows)} iterations; run again to resume",
              flush=True)
        return None, False


def _first(r: np.ndarray, steps: np.ndarray, threshold: float) -> float | None:
    hit = np.flatnonzero(r >= threshold)
    return float(steps[hit[0]]) if hit.size else None


def _r2(method: str, state, s: dict, episodes: int = 8) -> dict:
    """R^2 of the perceived means, aligned on one episode (`pc.align_similarity`), on the
    others (Fig. 26)."""
    env = _env(method, s["length"])
    program = pc.programs.lqr_force_jax() if method == "force" else pc.programs.lqr_jax()
    traj = jax.device_get(jax.jit(lambda p, k: pc.rollout(
        env, program, state.network, state.symbols, p, k, num_episodes=episodes,
        episode_length=s["length"]))(state.params, jax.random.key(7)))
    mask = np.asarray(traj.mask) > 0
    obs, truth = np.asarray(traj.obs), np.asarray(traj.true_symbols)
    mean = np.asarray(jax.jit(lambda o: pc.perceive(state, o))(
        obs.reshape((-1, *obs.shape[2:])))).reshape((*mask.shape, 4))
    e0, held = mask[:, 0], mask.copy()
    held[:, 0] = False
    if e0.sum() < 10 or held.sum() < 20:
        return {"note": "episodes too short to align"}
    align = pc.align_similarity(mean[:, 0][e0], truth[:, 0][e0])
    r2 = pc.r2_score(truth[held], align(mean[held]))
    return {f"R2_{n}": float(v) for n, v in zip(_NAMES, r2, strict=True)}


def _plot(out: Path, curves: dict, length: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 5))
    for i, (method, per_seed) in enumerate(curves.items()):
        per_seed = [(st, r) for st, r in per_seed if len(r)]
        if not per_seed:
            continue
        top = min(st[-1] for st, _ in per_seed)
        grid = np.linspace(0, top, 200)
        ys = np.stack([np.interp(grid, st, r) for st, r in per_seed])
        color = f"C{i}"
        ax.plot(grid, ys.mean(0), color=color, label=f"{method} ({len(per_seed)} seeds)")
        ax.fill_between(grid, ys.min(0), ys.max(0), color=color, alpha=0.2)
    for thr in (195, 199):
        ax.axhline(thr * length / 200, color="k", ls=":", lw=0.8)
    ax.set_xlabel("environment steps (transitions)")
    ax.set_ylabel(f"mean return (max {length})")
    ax.set_title("Cart-pole from pixels: mean and min-max band over seeds")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "curves.png", dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.cartpole_long",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("dir", type=Path)
    p.add_argument("--quick", action="store_true", help="small sizes (CPU minutes)")
    p.add_argument("--iters", type=int, default=3000)
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--first-seed", type=int, default=0,
                   help="seeds first-seed .. first-seed + seeds - 1 (parallel pieces)")
    p.add_argument("--summary-only", action="store_true",
                   help="train nothing: summarise and plot every phase found in DIR")
    p.add_argument("--methods", default=",".join(METHODS))
    p.add_argument("--budget-s", type=float, default=float("inf"))
    p.add_argument("--episodes", type=int, default=None)
    p.add_argument("--length", type=int, default=None)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="a size (repeatable): " + ", ".join(
                       f"{k} (quick {v.quick!r}, full {v.full!r})" for k, v in SETTINGS.items()))
    a = p.parse_args(argv)
    methods = [m for m in a.methods.split(",") if m]
    bad = [m for m in methods if m not in METHODS]
    if bad or not methods:
        p.error(f"--methods must be a comma list of {', '.join(METHODS)}, got {a.methods!r}")
    if a.first_seed < 0:
        p.error(f"--first-seed must be >= 0, got {a.first_seed}")
    for name in ("iters", "seeds", "episodes", "length"):
        v = getattr(a, name)
        if v is not None and v < 1:
            p.error(f"--{name} must be >= 1, got {v}")
    try:
        s = _sizes(a.quick, a.episodes, a.length, a.set)
    except ValueError as e:
        p.error(str(e))
    a.dir.mkdir(parents=True, exist_ok=True)
    deadline = time.perf_counter() + a.budget_s
    summary, curves = {"sizes": {**s, "feat": list(s["feat"])}, "iterations": a.iters,
                       "device": jax.devices()[0].device_kind, "runs": []}, {}
    # Round-robin over seeds first, so that a budget spreads over every method.
    if a.summary_only:
        found = sorted({int(d.name.rsplit("_s", 1)[1]) for d in a.dir.glob("*_s*")
                        if d.is_dir() and d.name.rsplit("_s", 1)[0] in methods})
        seeds = found
    else:
        seeds = list(range(a.first_seed, a.first_seed + a.seeds))
    for seed in seeds:
        for method in methods:
            name = f"{method}_s{seed}"
            if a.summary_only:
                if not (a.dir / name / "curve.csv").exists():
                    continue
                state, done = None, len(_read_curve(a.dir / name / "curve.csv")) >= a.iters
            else:
                state, done = _run_phase(a.dir, name, a.iters, deadline,
                                         lambda ck, cb, m=method, sd=seed:
                                         _train(m, s, a.iters, sd, ck, cb))
            rows = _read_curve(a.dir / name / "curve.csv")
            r = np.array([float(x["mean_return"]) for x in rows])
            steps = np.cumsum([float(x["mean_length"]) * s["episodes"] for x in rows])
            curves.setdefault(method, []).append((steps, r))
            run = {"method": method, "seed": seed, "iterations_done": len(r), "finished": done,
                   "env_steps": float(steps[-1]) if len(r) else 0.0,
                   "final_return_last10": float(r[-10:].mean()) if len(r) else None,
                   "env_steps_to_195": _first(r, steps, 195 * s["length"] / 200),
                   "env_steps_to_199": _first(r, steps, 199 * s["length"] / 200),
                   "wall_s": float(rows[-1]["wall_s"]) if rows else 0.0}
            ckpts = sorted((a.dir / name).glob("ckpt_*.msgpack"))
            saved = a.dir / name / "run.json"
            if a.summary_only and saved.exists():  # R^2 was measured by the training call
                run.update({k: v for k, v in json.loads(saved.read_text()).items()
                            if k.startswith("R2_")})
                ckpts = []
            if state is None and ckpts and method not in ("ppo", "pg"):
                at = max(int(c.stem.split("_")[1]) for c in ckpts)  # restore, no training
                state = _train(method, s, at, seed, str(a.dir / name), None)
            if state is not None and method not in ("ppo", "pg"):
                run.update(_r2(method, state, s))
            if not a.summary_only:
                saved.write_text(json.dumps(run))
            summary["runs"].append(run)
            print(json.dumps(run), flush=True)
            (a.dir / "summary.json").write_text(json.dumps(summary, indent=1))
    _plot(a.dir, curves, s["length"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
