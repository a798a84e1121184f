"""Long, resumable grid-world runs in pieces: go to pose, stacked collect wood, policy gradients.

The `perceptor-gridworld` suite runs everything (policy gradients, ablations, images) in one
go; this runs only the two perceptor-gradient phases of it, at the suite's sizes, under a wall
budget, so a long full-size run can be made from several short sessions (e.g. 10-minute GPU
calls). With `--pg-iters N` a third phase trains the go-to-pose policy-gradient baseline (goal
drawn as an arrow, the same learning rule) for the env-step comparison. Each
phase keeps its newest checkpoint and a per-iteration curve in `DIR/<phase>/`; running the
same command again resumes where the last one stopped. Once all phases are done it evaluates
both perceptors greedily (confusion matrices), re-perceives their decoders' images of
symbolic specifications (as trained and refitted to the perceptor's own codes, against the
renderer's images of the same specifications), and writes `DIR/summary.json`,
`DIR/curves.png` (returns against environment steps) and `DIR/generated_joint.png`.

    python -m benchmarks.gridworld_long DIR [--quick] [--pose-iters N] [--cw-iters N]
        [--episodes N] [--cw-episodes N] [--pg-iters N] [--pg-episodes N] [--budget-s S]
        [--eval-episodes N] [--seed S] [--refine-steps N] [--set key=value ...]

Settings not named here are the suite's: `--set key=value` takes the same keys as
`python -m benchmarks perceptor-gridworld --set` (see its `--help`), e.g.
`--set recon=10`; the learning rule is the library's default.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import sys
import time
from pathlib import Path

import jax
import numpy as np

from benchmarks._settings import parse_assignments, resolve
from benchmarks.suites.perceptor_gridworld import (
    NAMES,
    POSE,
    SETTINGS,
    _config,
    _first_reach,
    _oracle_return,
    _settings,
    _smooth,
    image_grid,
    reperception,
    spec_title,
    specifications,
)
from jaxabs import latest_checkpoint, save_checkpoint
from jaxabs.perceptor import CategoricalSymbols, ProgramEnv, StackedConfig, train, train_stacked
from jaxabs.perceptor import evaluate_symbols as evaluate
from jaxabs.perceptor.envs import OPTIMAL_RETURN_GO_TO_POSE, GridWorld
from jaxabs.perceptor.programs import astar_jax

_COLUMNS = ("iteration", "mean_return", "mean_length", "wall_s")


class _OutOfTime(Exception):
    pass


def _read_curve(path: Path, upto: int | None = None) -> list[dict]:
    """Rows of `path` with iteration <= `upto` (a run killed after its last checkpoint
    leaves rows that the resumed run recomputes)."""
    if not path.exists():
        return []
    with path.open() as f:
        return [r for r in csv.DictReader(f) if upto is None or int(r["iteration"]) <= upto]


def _write_curve(path: Path, rows: list[dict]) -> None:
    tmp = path.with_suffix(".tmp")
    with tmp.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=_COLUMNS)
        w.writeheader()
        w.writerows(rows)
    tmp.replace(path)


def _phase(name: str, out: Path, total: int, deadline: float, run) -> tuple[object, bool]:
    """Runs `run(checkpoint_dir, callback)` until `total` iterations or the deadline.

    Returns `(state or None, finished)`."""
    d = out / name
    d.mkdir(parents=True, exist_ok=True)
    ck = latest_checkpoint(d)
    start = int(ck.stem.split("_")[1]) if ck is not None else 0
    rows = _read_curve(d / "curve.csv", start)
    offset = float(rows[-1]["wall_s"]) if rows else 0.0
    t0 = time.perf_counter()

    def callback(step, state, metrics):
        n = len(metrics["mean_return"])
        now = time.perf_counter() - t0 + offset
        for j in range(n):
            rows.append({"iteration": step - n + 1 + j,
                         "mean_return": float(metrics["mean_return"][j]),
                         "mean_length": float(metrics["mean_length"][j]),
                         "wall_s": round(now, 2)})
        _write_curve(d / "curve.csv", rows)
        recent = np.mean([float(r["mean_return"]) for r in rows[-20:]])
        print(f"{name}: iteration {step}/{total}, return (last 20) {recent:.3f}, "
              f"{now:.0f} s", flush=True)
        out_of_time = time.perf_counter() > deadline and step < total
        if out_of_time:
            save_checkpoint(d / f"ckpt_{step}.msgpack", state, step=step)
        keep = latest_checkpoint(d)  # the training loop saves every 100 iterations and at the end
        for old in d.glob("ckpt_*.msgpack"):
            if old != keep:
                old.unlink()
        if out_of_time:
            raise _OutOfTime

    if start >= total:
        print(f"{name}: done ({start} iterations), restoring", flush=True)
    else:
        print(f"{name}: from iteration {start} to {total}", flush=True)
    try:
        state = run(str(d), callback)
    except _OutOfTime:
        print(f"{name}: wall budget spent; run the same command again to resume", flush=True)
        return None, False
    return state, True


def _curve(out: Path, phase: str, n: int) -> tuple[np.ndarray, np.ndarray, float | None]:
    """Returns, cumulative env steps (`n` episodes per iteration) and training wall seconds
    of a phase."""
    rows = _read_curve(out / phase / "curve.csv")
    r = np.array([float(x["mean_return"]) for x in rows])
    steps = np.cumsum([float(x["mean_length"]) * n for x in rows])
    return r, steps, float(rows[-1]["wall_s"]) if rows else None


def _plot(out: Path, optimum: dict, episodes: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 4))
    panels = [("go_to_pose", [("pose", "perceptor gradients (autoencoding)", "C0"),
                              ("pg", "policy gradients (goal arrow)", "C1")]),
              ("collect_wood", [("cw", "stacked perceptors (autoencoding)", "C0")])]
    for ax, (task, phases) in zip(axes, panels, strict=True):
        for phase, label, color in phases:
            if phase not in episodes:
                continue
            r, steps, _ = _curve(out, phase, episodes[phase])
            if len(r):
                ax.plot(steps, r, alpha=0.25, color=color)
                ax.plot(steps, _smooth(r), color=color, label=label)
        ax.axhline(optimum[task], color="k", ls="--", lw=1, label=f"optimal {optimum[task]:.2f}")
        ax.axhline(0.98 * optimum[task], color="k", ls=":", lw=1, label="98% of optimal")
        ax.set_title(task.replace("_", " "))
        ax.set_xlabel("environment steps")
        ax.set_ylabel("mean return per episode (sampled symbols)")
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "curves.png", dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.gridworld_long",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("dir", type=Path, help="checkpoints, curves and summary (resumed from)")
    p.add_argument("--quick", action="store_true", help="the suite's quick sizes (CPU)")
    p.add_argument("--pose-iters", type=int, default=2000)
    p.add_argument("--cw-iters", type=int, default=3000)
    p.add_argument("--episodes", type=int, default=None,
                   help="episodes per iteration (default: the suite's)")
    p.add_argument("--cw-episodes", type=int, default=None,
                   help="episodes per iteration for collect wood (default: --episodes)")
    p.add_argument("--pg-iters", type=int, default=0,
                   help="go-to-pose policy-gradient iterations after the two phases (default 0)")
    p.add_argument("--pg-episodes", type=int, default=None,
                   help="episodes per policy-gradient iteration (default: --episodes)")
    p.add_argument("--budget-s", type=float, default=float("inf"),
                   help="stop (with a checkpoint) after this many seconds of training")
    p.add_argument("--eval-episodes", type=int, default=1000)
    p.add_argument("--seed", type=int, default=0,
                   help="PRNG seed (a resumed run must be given the same one)")
    p.add_argument("--refine-steps", type=int, default=None,
                   help="Adam steps of the decoder refit before re-perceiving decoder images "
                        "(default: the suite's; 0 skips re-perception)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="a setting of the perceptor-gridworld suite (repeatable): "
                        + ", ".join(sorted(SETTINGS)))
    a = p.parse_args(argv)
    try:
        values = resolve("perceptor-gridworld", SETTINGS, quick=a.quick,
                         overrides=parse_assignments(a.set))
        s = _settings(a.quick, values)
    except ValueError as e:
        p.error(str(e))
    if a.pg_iters < 0:
        p.error(f"--pg-iters must be >= 0, got {a.pg_iters}")
    for name in ("pose_iters", "cw_iters", "episodes", "cw_episodes", "pg_episodes",
                 "eval_episodes"):
        v = getattr(a, name)
        if v is not None and v < 1:
            p.error(f"--{name.replace('_', '-')} must be >= 1, got {v}")
    if a.seed < 0:
        p.error(f"--seed must be >= 0, got {a.seed}")
    if a.refine_steps is not None and a.refine_steps < 0:
        p.error(f"--refine-steps must be >= 0, got {a.refine_steps}")
    if not a.budget_s > 0:
        p.error(f"--budget-s must be > 0, got {a.budget_s}")
    a.dir.mkdir(parents=True, exist_ok=True)
    seed_file = a.dir / "seed.json"
    resumed = json.loads(seed_file.read_text())["seed"] if seed_file.exists() else a.seed
    if resumed != a.seed:
        p.error(f"--seed {a.seed} differs from the seed {resumed} of the run being resumed "
                f"in {a.dir}")
    seed_file.write_text(json.dumps({"seed": a.seed}))
    deadline = time.perf_counter() + a.budget_s
    # Seed 0 keeps the keys of the runs quoted in README (1, 2, 3, 4).
    key = {name: jax.random.key(1000 * a.seed + i)
           for i, name in enumerate(("pose", "cw", "optimum", "eval", "pg"), start=1)}
    if a.episodes is not None:
        s["n"] = a.episodes
    s_cw = dict(s, n=a.cw_episodes or s["n"])
    s_pg = dict(s, n=a.pg_episodes or s["n"])
    spec = s["spec"]
    go = GridWorld("go_to_pose", render_spec=spec)
    cw = GridWorld("collect_wood", render_spec=spec)
    go_env = ProgramEnv(go, astar_jax("go_to_pose"))
    cw_env = ProgramEnv(cw, astar_jax("collect_wood"))
    print(f"devices {jax.devices()}; images {spec.shape}; settings "
          f"{ {k: v for k, v in s.items() if k != 'spec'} }; collect-wood episodes {s_cw['n']}",
          flush=True)

    def run_pose(ckdir, callback):
        cfg = _config(s, a.pose_iters, autoencode=True, length=go.max_steps, lr=s["lr"])
        cfg = dataclasses.replace(cfg, checkpoint_dir=ckdir, checkpoint_every=100)
        return train(go_env, None, symbols=CategoricalSymbols(POSE), key=key["pose"],
                     config=cfg, callback=callback)[0]

    pose, done = _phase("pose", a.dir, a.pose_iters, deadline, run_pose)
    if not done:
        return 3

    def run_cw(ckdir, callback):
        cfg = _config(s_cw, a.cw_iters, autoencode=True, length=cw.max_steps, lr=s["lr"],
                      recon=s["recon_cw"])
        cfg = dataclasses.replace(cfg, checkpoint_dir=ckdir, checkpoint_every=100)
        st = StackedConfig(train=cfg, pretrained_learning_rate=s["lr"] / s["pose_lr_div"])
        return train_stacked(cw_env, key=key["cw"], config=st,
                             pose_params=pose.params, callback=callback)[0]

    stk, done = _phase("cw", a.dir, a.cw_iters, deadline, run_cw)
    if not done:
        return 3

    if a.pg_iters:
        pg_env = GridWorld("go_to_pose", render_spec=spec, show_goal=True)

        def run_pg(ckdir, callback):
            cfg = _config(s_pg, a.pg_iters, autoencode=False, length=go.max_steps,
                          lr=s["lr_pg"])
            cfg = dataclasses.replace(cfg, checkpoint_dir=ckdir, checkpoint_every=100)
            return train(pg_env, None, symbols=CategoricalSymbols((pg_env.num_actions,)),
                         key=key["pg"], config=cfg, callback=callback)[0]

        _, done = _phase("pg", a.dir, a.pg_iters, deadline, run_pg)
        if not done:
            return 3

    optimum = {"go_to_pose": OPTIMAL_RETURN_GO_TO_POSE,
               "collect_wood": _oracle_return(GridWorld("collect_wood", observation="symbols"),
                                              astar_jax("collect_wood"), key=key["optimum"],
                                              episodes=20000, length=cw.max_steps)}
    summary = {"images": list(spec.shape), "settings": {k: v for k, v in s.items()
                                                        if k != "spec"},
               "collect_wood_episodes": s_cw["n"], "optimum": optimum, "seed": a.seed,
               "devices": [str(d) for d in jax.devices()]}
    chunk = min(a.eval_episodes, 250)
    refine_steps = s["refine_steps"] if a.refine_steps is None else a.refine_steps
    episodes = {"pose": s["n"], "cw": s_cw["n"]}
    for phase, task, env, st, length in [
            ("pose", "go_to_pose", go_env, pose, go.max_steps),
            ("cw", "collect_wood", cw_env, stk, cw.max_steps)]:
        r, steps, wall = _curve(a.dir, phase, episodes[phase])
        hit_it, hit_steps = _first_reach({"mean_return": r, "env_steps": steps},
                                         0.98 * optimum[task])
        ev = evaluate(env, None, st, key=key["eval"], num_episodes=a.eval_episodes,
                      episode_length=length, chunk=chunk)
        summary[task] = {
            "iterations": len(r), "final_return(last20)": float(np.mean(r[-20:])),
            "iters_to_98%opt": hit_it, "env_steps_to_98%opt": hit_steps,
            "train_wall_s": wall,
            "greedy_return": ev["mean_return"],
            "accuracy": dict(zip(NAMES[task], ev["accuracy"], strict=True)),
            "confusion": {n: c.tolist() for n, c in zip(NAMES[task], ev["confusion"],
                                                         strict=True)}}
        print(f"{task}: " + json.dumps({k: v for k, v in summary[task].items()
                                        if k != "confusion"}), flush=True)
        if refine_steps:
            m, images = reperception(task, env, st, key=jax.random.fold_in(key["eval"], 1),
                                     refine_steps=refine_steps)
            summary[task]["reperception"] = m
            print(f"{task} re-perception: " + json.dumps(m), flush=True)
            if task == "collect_wood":
                import matplotlib

                matplotlib.use("Agg")
                import matplotlib.pyplot as plt

                spec_rows = specifications(task)[:8]
                titles = [spec_title(r) for r in spec_rows]
                fig = image_grid([(label, images[name][:8], titles)
                                  for name, label in (("generated", "decoder"),
                                                      ("refined", "refitted decoder"),
                                                      ("rendered", "renderer"))])
                fig.savefig(a.dir / "generated_joint.png", dpi=110)
                plt.close(fig)
    if a.pg_iters:
        episodes["pg"] = s_pg["n"]
        r, steps, _ = _curve(a.dir, "pg", s_pg["n"])
        hit_it, hit_steps = _first_reach({"mean_return": r, "env_steps": steps},
                                         0.98 * optimum["go_to_pose"])
        ours = summary["go_to_pose"]["env_steps_to_98%opt"]
        pg = {"iterations": len(r), "episodes": s_pg["n"],
              "final_return(last20)": float(np.mean(r[-20:])),
              "best_return(20-iteration mean)": float(np.max(_smooth(r))),
              "iters_to_98%opt": hit_it, "env_steps_to_98%opt": hit_steps,
              "env_steps_total": float(steps[-1])}
        if ours is not None:
            # A lower bound when policy gradients never reach 98%: all their steps count.
            pg["env_step_ratio_pg_over_perceptor"] = (hit_steps or float(steps[-1])) / ours
            pg["ratio_is_lower_bound"] = hit_steps is None
        summary["go_to_pose_policy_gradients"] = pg
        print("go_to_pose_policy_gradients: " + json.dumps(pg), flush=True)
    (a.dir / "summary.json").write_text(json.dumps(summary, indent=1))
    _plot(a.dir, optimum, episodes)
    return 0


if __name__ == "__main__":
    sys.exit(main())
