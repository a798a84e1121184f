"""pimachine-throughput: candidate-optimisation steps per second vs batch size, with kozax.

One candidate-step = forward + backward (+ optimiser update) over a 100-step trace for one
candidate program. The programs are kozax's own random initial population (+, -, * over
x, v and constants, at most 15 nodes), converted node for node to pi-machine tapes, so both
libraries optimise the constants of exactly the same programs on the same trace and device.
Compile time is reported separately (`.lower().compile()`).
"""

from __future__ import annotations

import ast

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks import Setting, register
from benchmarks.suites._pimachine_common import simulate_oscillator
from jaxabs import pimachine as pm
from jaxabs.pimachine.engine import (
    Capacity,
    EvalConfig,
    OptConfig,
    Tape,
    encode,
    make_trace_arrays,
    optimise,
    stack_encoded,
)

FNS = ("+", "-", "*")
_OPS = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*"}


def _from_kozax(text: str) -> pm.Program:
    """kozax's `tree_to_string` output -> pi-machine program (parsed with `ast`, never run)."""
    def go(n):
        if isinstance(n, ast.BinOp) and type(n.op) in _OPS:
            return pm.Call(_OPS[type(n.op)], (go(n.left), go(n.right)))
        if isinstance(n, ast.UnaryOp) and isinstance(n.op, ast.USub) and \
                isinstance(n.operand, ast.Constant):
            return pm.Param((-float(n.operand.value),))
        if isinstance(n, ast.Constant):
            return pm.Param((float(n.value),))
        if isinstance(n, ast.Name) and n.id in ("x", "v"):
            return pm.Var(n.id)
        raise ValueError(f"unsupported kozax node {ast.dump(n)}")
    return pm.Program(pm.Action("accel", go(ast.parse(text, mode="eval").body)))


def _kozax_gp(batch, steps):
    import optax
    from kozax.fitness_functions.SR_fitness_function import SymbolicRegressionFitnessFunction
    from kozax.genetic_programming import GeneticProgramming
    return GeneticProgramming(
        num_generations=1, population_size=batch,
        fitness_function=SymbolicRegressionFitnessFunction(), operator_list=None,
        variable_list=[["x", "v"]], max_nodes=15, max_init_depth=4,
        constant_optimization=True, constant_optimization_steps=steps,
        optimize_constants_elite=batch, optimizer_class=optax.adagrad,
        device_type=jax.default_backend())


@register("pimachine-throughput", cost=22, exclusive=True,
          description="pi-machine: candidate-steps/s vs batch size "
          "(forward + backward over a 100-step trace), kozax on the same programs",
          thesis="sec. 5.5 (speed; thesis ~1e3 candidate-steps/s in Clojure)",
          settings={"batches": Setting("256", "", "comma list of batch sizes (empty: "
                                       "2,64,1024,4096,16384 on CPU, 2,64,1024,16384,65536 on "
                                       "GPU)"),
                    "steps": Setting(0, 0, "optimiser steps per call (0: 20 quick or on GPU, "
                                     "else 50)")})
def run(ctx):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    gpu = jax.default_backend() == "gpu"
    if gpu:
        batches = [2, 64, 1024, 16384, 65536]
    else:
        batches = [2, 64, 1024, 4096, 16384]
    if ctx.settings["batches"]:  # e.g. "16384,32768" for a short GPU probe
        try:
            batches = [int(b) for b in ctx.settings["batches"].split(",")]
        except ValueError:
            raise ValueError("pimachine-throughput: setting 'batches' must be a comma list of "
                             f"integers, got {ctx.settings['batches']!r}.") from None
        if any(b < 2 or b % 2 for b in batches):
            raise ValueError("pimachine-throughput: setting 'batches' must hold even sizes "
                             f">= 2 (kozax needs an even batch), got {batches}.")
    if ctx.settings["steps"] < 0:
        raise ValueError("pimachine-throughput: setting 'steps' must be >= 0, got "
                         f"{ctx.settings['steps']}.")
    steps = ctx.settings["steps"] or (20 if (ctx.quick or gpu) else 50)
    trace = simulate_oscillator(-4.0, -0.3)
    T = trace.length
    tr = make_trace_arrays(trace, mode="per_step", K=1, W=1, var_order=["x", "v"],
                           action_index={"accel": 0}, d_max=3.0, e_max=0.01)
    cap = Capacity(1, 16, 8, 8, 8, 1)
    cfg = OptConfig(EvalConfig(FNS, cap.S), steps=steps, learning_rate=0.1, snap_steps=0)
    data = (jnp.asarray(np.c_[trace.variables["x"], trace.variables["v"]]),
            jnp.asarray(trace.thetas[:, 0]))
    rows, notes = [], []
    key = jax.random.key(0)
    for B in batches:
        k_pop, k_opt = jax.random.split(jax.random.fold_in(key, B))
        row = {"batch": B, "device": jax.devices()[0].device_kind}
        kozax_ok = True
        try:
            gp = _kozax_gp(B, steps)
            gp.optimizer = gp.optimizer_class(gp.constant_step_size)  # set in evaluate_population
            pop = gp.initialize_population(k_pop)
            cands = pop.reshape(B, *pop.shape[2:])
            texts = [gp.tree_to_string(c[0]) for c in np.asarray(cands[: min(B, 4096)])]
        except Exception as e:  # kozax unavailable or failing on this device
            kozax_ok = False
            notes.append(f"kozax failed at B={B}: {type(e).__name__}: {e}")
            texts = ["(x)*(-1.0)+(v)"]
        progs = []
        for t in texts:
            try:
                progs.append(_from_kozax(t))
            except ValueError:
                continue
        progs = [progs[i % len(progs)] for i in range(B)]
        encs = [encode(p, cap, functions=FNS, var_index={"x": 0, "v": 1},
                       var_dims={"x": 1, "v": 1}, action_index={"accel": 0}) for p in progs]
        tape, params, vidx = stack_encoded(encs)
        args = (Tape(*map(jnp.asarray, tape)), jnp.asarray(params), jnp.asarray(vidx),
                jnp.ones((B, cap.P), bool), tr)
        _, tm = ctx.time_jitted(lambda a, b, c, d, e: optimise(a, b, c, d, e, cfg), *args,
                                repeats=2, min_time=0.2)
        row["ours_steps_per_s"] = B * steps / tm["run_s"]
        row["ours_compile_s"] = tm["compile_s"]
        if kozax_ok:
            keys = jax.random.split(k_opt, B)

            def kz(c, d, k, gp=gp):
                return gp.jit_optimize(c + 0.0, d, k, 0.1)
            try:
                _, tk = ctx.time_jitted(kz, cands, data, keys, repeats=2, min_time=0.2)
                row["kozax_steps_per_s"] = B * steps / tk["run_s"]
                row["kozax_compile_s"] = tk["compile_s"]
                row["speedup"] = row["ours_steps_per_s"] / row["kozax_steps_per_s"]
            except Exception as e:
                notes.append(f"kozax optimise failed at B={B}: {type(e).__name__}: {e}")
        rows.append(row)
        ctx.log(f"B={B}: ours {row['ours_steps_per_s']:.3g}/s, kozax "
                f"{row.get('kozax_steps_per_s', float('nan')):.3g}/s")
    fig, ax = plt.subplots(figsize=(6, 4))
    bs = [r["batch"] for r in rows]
    ax.loglog(bs, [r["ours_steps_per_s"] for r in rows], "-o", label="pi-machine (jaxabs)")
    if all("kozax_steps_per_s" in r for r in rows):
        ax.loglog(bs, [r["kozax_steps_per_s"] for r in rows], "-s", label="kozax")
    ax.axhline(1e3, color="gray", ls=":", label="thesis (Clojure) ~1e3")
    ax.set_xlabel("batch (candidates optimised together)")
    ax.set_ylabel("candidate-steps / s")
    ax.set_title(f"{rows[0]['device']}: T={T}, {steps} AdaGrad steps per call", fontsize=9)
    ax.legend(fontsize=8)
    ctx.savefig(fig, "throughput")
    best = max(rows, key=lambda r: r["ours_steps_per_s"])
    metrics = {"peak_steps_per_s": best["ours_steps_per_s"], "peak_batch": best["batch"]}
    sp = [r["speedup"] for r in rows if "speedup" in r]
    if sp:
        metrics["speedup_vs_kozax_at_peak"] = best.get("speedup", float("nan"))
        metrics["speedup_vs_kozax_min"] = min(sp)
    notes.append("programs: kozax's random initial population (<= 15 nodes), identical trees "
                 "in both libraries; kozax needs an even batch, so the smallest batch is 2.")
    notes.append("ours: vmapped tape interpreter, AdaGrad, L2 action error; kozax: its "
                 "constant optimiser (optax.adagrad, MSE), same step count.")
    return {"metrics": metrics, "table": rows, "notes": notes,
            "timings": {f"B{r['batch']}": {"compile_s": r["ours_compile_s"],
                                           "run_s": r["batch"] * steps / r["ours_steps_per_s"]}
                        for r in rows}}
