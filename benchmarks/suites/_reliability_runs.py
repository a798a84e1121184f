"""Small, seeded runs of the three drivers: determinism, sharding and kill-and-resume checks.

Shared by `tests/reliability` and the `reliability` suite.
`python -m benchmarks.suites._reliability_runs OUT.npz [--full]` runs the sharded pieces (and
with `--full` the drivers) in a fresh process, e.g. one started by `launch_four_devices` with
`XLA_FLAGS=--xla_force_host_platform_device_count=4`, and saves the results;
`... train-until-killed DIR PAUSE_S` trains with a checkpoint and a pause after every update.
"""

from __future__ import annotations

import functools
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np


def physics_arrays(T: int = 40) -> tuple[dict, list, np.ndarray]:
    """x'' = -4 x - 0.3 v, sampled every 0.05 s (the thesis's spring-damper, Fig. 41):
    `(variables, actions, thetas)` for `pm.Trace`."""
    dt = 0.05
    x, v = np.empty(T), np.empty(T)
    x[0], v[0] = 1.0, 0.0
    for t in range(T - 1):
        a = -4.0 * x[t] - 0.3 * v[t]
        x[t + 1], v[t + 1] = x[t] + dt * v[t], v[t] + dt * a
    return {"x": x, "v": v}, ["accel"] * T, -4.0 * x - 0.3 * v


def physics_trace(T: int = 40):
    from jaxabs import pimachine as pm
    return pm.Trace(*physics_arrays(T))


def induce_spec():
    from jaxabs import pimachine as pm
    return pm.Spec(actions={"accel": 1})


def induce_config():
    from jaxabs import pimachine as pm
    return pm.SearchConfig(steps=40, restarts=2, batch_size=16)


def induce_run(seed: int = 0, max_iterations: int = 3) -> dict:
    from jaxabs import pimachine as pm
    res = pm.induce(physics_trace(), induce_spec(), key=jax.random.key(seed),
                    config=induce_config(), max_iterations=max_iterations)
    return {"induce_program": np.array(str(res.program)),
            "induce_loss": np.float64(res.loss),
            "induce_best": np.array([str(s.program) for s in res.best]),
            "induce_best_loss": np.array([s.loss for s in res.best], np.float64),
            "induce_popped_loss": np.array(res.history["popped_loss"], np.float64)}


def tiny_train_config(**kw):
    from jaxabs import perceptor as pc
    args = {"iterations": 3, "num_episodes": 2, "episode_length": 5, "conv_features": (4,),
            "hidden": 8, "chunk_size": 1, "verbose": False}
    args.update(kw)
    return pc.TrainConfig(**args)


def flat_params(params) -> np.ndarray:
    return np.concatenate([np.asarray(x).ravel() for x in jax.tree_util.tree_leaves(params)])


def train_run(seed: int = 0, callback=None, **kw) -> dict:
    """`pc.train` on CartPoleTwin through the pure-JAX LQR program (tiny net, 3 updates)."""
    from jaxabs import perceptor as pc
    state, hist = pc.train(pc.envs.CartPoleTwin(), pc.programs.lqr_jax(),
                           symbols=pc.GaussianSymbols(4), key=jax.random.key(seed),
                           config=tiny_train_config(**kw), callback=callback)
    return {"train_params": flat_params(state.params),
            "train_return": np.asarray(hist["mean_return"]),
            "train_loss": np.asarray(hist["loss"]),
            "train_key": np.asarray(state.key)}


@functools.cache
def train_run_cached(seed: int = 0) -> dict:
    """`train_run(seed)` once per process, plus `train_params_steps [iterations, P]`."""
    steps = []
    out = train_run(seed, callback=lambda step, state, m: steps.append(flat_params(state.params)))
    out["train_params_steps"] = np.stack(steps)
    return out


def segment_fixations(seed: int = 0) -> np.ndarray:
    """Three dwell clusters (pick at A, transition, place at B) on the table plane."""
    rng = np.random.default_rng(seed)
    a, b = np.array([0.2, 0.3]), np.array([0.7, 0.6])
    parts = [a + 0.01 * rng.standard_normal((12, 2)),
             np.linspace(a, b, 6) + 0.01 * rng.standard_normal((6, 2)),
             b + 0.01 * rng.standard_normal((12, 2))]
    return np.concatenate(parts).astype(np.float32)


PLANS = [[("pick", "cube-1", "cube-1-loc"), ("place", "cube-1", "building-area")],
         [("pick", "cube-1", "cube-1-loc"), ("place", "cube-1", "building-area"),
          ("pick", "cube-2", "cube-2-loc"), ("place", "cube-2", "building-area")]]
RATES = {"lambda_m": 60.0, "lambda_s": 5.0, "d_max": 1.2}


def segments_run(seed: int = 0, method: str = "is", num_samples: int = 200,
                 num_plans: int = 1) -> dict:
    from jaxabs import glide
    seg = glide.infer_segments(segment_fixations(), PLANS[:num_plans], key=jax.random.key(seed),
                               num_samples=num_samples, method=method, bucket=32, **RATES)
    out = {f"seg_{method}_cuts": np.asarray(seg.cuts),
           f"seg_{method}_plan_probs": np.asarray(seg.plan_probs),
           f"seg_{method}_log_evidence": np.asarray(seg.log_evidence)}
    if method == "is":
        out["seg_is_log_weights"] = np.asarray(seg.extras.log_weights)
        out["seg_is_ess"] = np.asarray(seg.ess)
    return out


def importance_run(shard: bool, seed: int = 0) -> dict:
    from jaxabs import infer
    imp = infer.Importance(infer.coin_flip_model,
                           num_samples=1024, batch_size=256, shard=shard)
    res = imp.run(jax.random.key(seed), 1.0)
    tag = "sharded" if shard else "single"
    return {f"is_{tag}_log_weights": np.asarray(res.log_weights),
            f"is_{tag}_ess": np.asarray(res.ess),
            f"is_{tag}_log_evidence": np.asarray(res.log_evidence)}


def induce_with_batch(seed: int = 0, max_iterations: int = 3) -> tuple[dict, tuple]:
    """`induce_run`, and a batch of 16 candidates of its trace built with `pm.engine` (the
    optimiser's arguments: tapes, parameters, variable indices, new-parameter mask, trace
    arrays and settings), for the determinism and sharding runs."""
    from jaxabs import pimachine as pm
    from jaxabs.pimachine import engine

    out = induce_run(seed, max_iterations)
    trace = physics_trace()
    texts = ["(accel (* -1.0 x))", "(accel (+ (* -2.0 x) (* -0.5 v)))", "(accel (- x v))",
             "(accel (* 0.5 (+ x v)))"]
    cap = engine.Capacity(1, 16, 8, 8, 8, 1)
    encs = [engine.encode(pm.parse(texts[i % len(texts)]), cap,
                          functions=pm.THESIS_FUNCTIONS, var_index={"x": 0, "v": 1},
                          var_dims={"x": 1, "v": 1}, action_index={"accel": 0})
            for i in range(16)]
    tape, params, vidx = engine.stack_encoded(encs)
    tr = engine.make_trace_arrays(trace, mode="per_step", K=1, W=1, var_order=["x", "v"],
                                  action_index={"accel": 0}, d_max=3.0, e_max=0.01)
    cfg = engine.OptConfig(engine.EvalConfig(pm.THESIS_FUNCTIONS, cap.S), steps=40,
                           learning_rate=0.1, snap_steps=0)
    batch = (engine.Tape(*map(jnp.asarray, tape)), jnp.asarray(params), jnp.asarray(vidx),
             jnp.ones((16, cap.P), bool), tr, cfg)
    return out, batch


def optimise_sharded(batch: tuple) -> dict:
    """One batch of pi-machine candidates optimised on one device and split over all."""
    from jaxabs import shard_batch
    from jaxabs.pimachine.engine import optimise
    tape, params, vidx, newp, tr, cfg = batch
    one = optimise(tape, params, vidx, newp, tr, cfg=cfg)
    sharded = optimise(*shard_batch((tape, params, vidx, newp)), tr, cfg=cfg)
    return {"opt_single_loss": np.asarray(one.loss), "opt_sharded_loss": np.asarray(sharded.loss),
            "opt_single_params": np.asarray(one.params),
            "opt_sharded_params": np.asarray(sharded.params),
            "opt_sharded_devices": np.int64(len(sharded.loss.sharding.device_set))}


def quick_runs() -> dict:
    """The sharded pieces and induce: sharded optimiser batch, sharded IS (about 10 s)."""
    out = {"device_count": np.int64(jax.device_count())}
    _, batch = induce_with_batch(max_iterations=1)
    out.update(optimise_sharded(batch))
    out.update(importance_run(shard=False))
    out.update(importance_run(shard=True))
    return out


def all_runs() -> dict:
    out = quick_runs()
    out.update(induce_run())
    out.update(train_run())
    out.update(segments_run(method="is", num_plans=2))
    out.update(segments_run(method="dp", num_plans=2))
    return out


def train_until_killed(ckpt_dir: str, pause_s: float) -> None:
    """`train_run` with a checkpoint after every update and a pause after each (to be killed)."""
    train_run(callback=lambda step, state, metrics: time.sleep(pause_s),
              checkpoint_dir=ckpt_dir, checkpoint_every=1)


ROOT = Path(__file__).resolve().parents[2]


def _launch(args: list[str], *, devices: int | None) -> subprocess.Popen:
    env = dict(os.environ, JAX_PLATFORMS="cpu", PYTHONPATH=str(ROOT))
    env.pop("XLA_FLAGS", None)
    if devices is not None:
        env["XLA_FLAGS"] = f"--xla_force_host_platform_device_count={devices}"
    return subprocess.Popen([sys.executable, "-m", "benchmarks.suites._reliability_runs", *args],
                            cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)


def launch_four_devices(out: Path, *extra: str) -> subprocess.Popen:
    """Starts `quick_runs` (or `all_runs` with `--full`) in a process with 4 CPU devices."""
    return _launch([str(out), *extra], devices=4)


def checkpoint_steps(ckpt_dir: Path) -> list[int]:
    return sorted(int(re.fullmatch(r"ckpt_(\d+)\.msgpack", p.name)[1])
                  for p in Path(ckpt_dir).glob("ckpt_*.msgpack"))


def launch_killable_training(ckpt_dir: Path, pause_s: float = 3.0) -> subprocess.Popen:
    return _launch(["train-until-killed", str(ckpt_dir), str(pause_s)], devices=None)


def kill_after_first_checkpoint(proc: subprocess.Popen, ckpt_dir: Path,
                                timeout_s: float = 240.0) -> int:
    """Waits for a checkpoint file, SIGKILLs `proc`; returns its exit status (-9)."""
    deadline = time.monotonic() + timeout_s
    ckpt_dir = Path(ckpt_dir)
    while not (ckpt_dir.exists() and checkpoint_steps(ckpt_dir)):
        if proc.poll() is not None:
            raise RuntimeError("the training subprocess ended before a checkpoint: "
                               f"{proc.stdout.read()[-3000:]}")
        if time.monotonic() > deadline:
            proc.kill()
            raise TimeoutError(f"no checkpoint in {ckpt_dir} within {timeout_s} s")
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    return proc.returncode


def eager_vs_jit_batch(batch: tuple):
    """Losses and outputs of a candidate batch: `(jitted, called without jit)`."""
    from jaxabs.pimachine.engine import evaluate, gather_vars
    tape, params, vidx, _, tr, cfg = batch

    def f(t, p, vi):
        ev = evaluate(t, p, gather_vars(tr.mem, vi), tr, cfg.eval)
        return ev.loss, ev.out

    f = jax.vmap(f)
    return jax.jit(f)(tape, params, vidx), f(tape, params, vidx)


def same(a: dict, b: dict) -> bool:
    """Bitwise equality of two result dicts."""
    return a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)


def kill_and_resume(workdir: Path) -> dict:
    """SIGKILLs a training subprocess after its first checkpoint and resumes it here."""
    ckpt = Path(workdir) / "ckpt"
    proc = launch_killable_training(ckpt, pause_s=3.0)
    ref = train_run_cached(0)
    rc = kill_after_first_checkpoint(proc, ckpt)
    done = checkpoint_steps(ckpt)[-1]
    resumed = train_run(0, checkpoint_dir=str(ckpt), checkpoint_every=1)
    return {"rc": rc, "killed_at": done, "same_params": bool(np.array_equal(
        resumed["train_params"], ref["train_params"])),
        "same_key": bool(np.array_equal(resumed["train_key"], ref["train_key"]))}


def host_fault_in_training(workdir: Path) -> tuple[str, list[int]]:
    """`pc.train` through a host program raising on its 9th call (in update 2 of 3)."""
    from jaxabs import perceptor as pc
    calls = [0]
    gain = -np.asarray(pc.programs.THESIS_K, np.float32)

    def flaky(symbols):
        calls[0] += 1
        if calls[0] == 9:
            raise RuntimeError("sensor dropout")
        return (np.asarray(symbols) @ gain > 0).astype(np.int32)

    prog = pc.host_program(flaky, (), np.int32, name="flaky-lqr")
    cfg = tiny_train_config(checkpoint_dir=str(workdir), checkpoint_every=1)
    try:
        pc.train(pc.envs.CartPoleTwin(), prog, symbols=pc.GaussianSymbols(4),
                 key=jax.random.key(0), config=cfg)
    except Exception as e:  # noqa: BLE001 - the error is the result
        return str(e), checkpoint_steps(workdir)
    return "no error", checkpoint_steps(workdir)


if __name__ == "__main__":
    jax.config.update("jax_platforms", "cpu")
    jax.config.update("jax_numpy_rank_promotion", "raise")
    if sys.argv[1] == "train-until-killed":
        train_until_killed(sys.argv[2], float(sys.argv[3]))
        sys.exit(0)
    np.savez(sys.argv[1], **(all_runs() if "--full" in sys.argv else quick_runs()))
    print("ok", jnp.zeros(()).devices())
