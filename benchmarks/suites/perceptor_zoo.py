"""Suite `perceptor-zoo`: one learning rule, many env x program pairs nobody tuned it for.

Each task is a Brax-protocol env (most of them `pc.envs.FunctionalEnv`s built from
three pure functions), a program and a symbol space, together spanning the axes a
user's task can differ on (observations, symbols, actions, horizon, reward density,
host / pure-JAX and stateless / stateful programs). Every task states its optimum
(the program acting on the true symbols, measured by a rollout) and an env-step
budget; the rule under test gets the task's horizon and iteration budget and nothing
else. Seeds are vmapped: one jitted call runs an iteration of all seeds.

A task succeeds on a seed when (a) greedy evaluation (the symbols' mode, >= 500
episodes) reaches 95% of the optimum within the budget, and (b) training does not
collapse: the mean return of the last 10% of iterations is >= 95% of the best 10%
window. The ablation runs the same zoo with one piece of the default removed (or
the thesis's literal rule).

References: thesis sec. 4.4 (Alg. 3, eq. 39-41); issue 23.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from benchmarks import Setting, register

__all__ = ["Rule", "Task", "make_tasks", "rules", "run_rule", "run_zoo"]


@dataclasses.dataclass(frozen=True)
class Task:
    """One zoo entry: env, program (None: identity), symbols, horizon, iteration budget."""

    name: str
    env: object
    program: Callable | None
    symbols: object
    horizon: int
    iterations: int
    axes: str
    make_program: Callable | None = None  # fresh program per run (stateful host programs)


# --- tasks ---------------------------------------------------------------------------------

def _dot_image(p, height: int = 8, width: int = 24):
    """`[H, W, 1]` bright Gaussian dot at column `(p + 1) / 2 * (W - 1)`, middle row."""
    import jax.numpy as jnp

    cols = jnp.arange(width, dtype=jnp.float32)
    rows = jnp.arange(height, dtype=jnp.float32)
    c = (p + 1.0) / 2.0 * (width - 1)
    img = jnp.exp(-0.5 * ((cols[None, :] - c) ** 2 + (rows[:, None] - (height - 1) / 2) ** 2))
    return img[:, :, None]


def dot_task(iterations: int = 300):
    """The issue's one-symbol task: 8x24 image of a dot at p in [-1, 1]; reward 1 when
    the host program's `symbol > 0` matches `p > 0`; 10 steps, a new dot every step."""
    import jax
    import jax.numpy as jnp

    from jaxabs import perceptor as pc

    def init(k):
        return {"symbols": jax.random.uniform(k, (1,), minval=-1.0, maxval=1.0)}

    def step(k, z, a, t):
        reward = (jnp.reshape(a, ()) == (z["symbols"][0] > 0)).astype(jnp.float32)
        return init(k), reward, jnp.bool_(False)

    env = pc.envs.FunctionalEnv(init, step, lambda z: _dot_image(z["symbols"][0]),
                                horizon=10, name="dot")
    prog = pc.host_program(lambda s: (np.asarray(s)[:, 0] > 0).astype(np.int32), (), np.int32,
                           name="symbol>0")
    return Task("dot 8x24 (issue)", env, prog, pc.GaussianSymbols(1), 10, iterations,
                "image 8x24; 1 Gaussian; discrete; 10 steps; dense; host stateless")


def memory_task(iterations: int = 300):
    """The dot is shown at step 0 only (blank frames after); a host program with memory
    latches its first decision and repeats it; reward 1 per step when it matches p > 0."""
    import jax
    import jax.numpy as jnp

    from jaxabs import perceptor as pc

    horizon = 10

    def init(k):
        return {"symbols": jax.random.uniform(k, (1,), minval=-1.0, maxval=1.0),
                "t": jnp.zeros((), jnp.int32)}

    def step(k, z, a, t):
        reward = (jnp.reshape(a, ()) == (z["symbols"][0] > 0)).astype(jnp.float32)
        return {"symbols": z["symbols"], "t": z["t"] + 1}, reward, jnp.bool_(False)

    def observe(z):
        return _dot_image(z["symbols"][0]) * (z["t"] == 0)

    env = pc.envs.FunctionalEnv(init, step, observe, horizon=horizon, name="memory")

    def make_program():
        memory = {"calls": 0, "latched": None}

        def latch(s):
            s = np.asarray(s)
            if memory["calls"] % horizon == 0 or memory["latched"] is None \
                    or memory["latched"].shape[0] != s.shape[0]:
                memory["latched"] = (s[:, 0] > 0).astype(np.int32)
            memory["calls"] = (memory["calls"] + 1) % horizon
            return memory["latched"].copy()

        return pc.host_program(latch, (), np.int32, name="latch first decision")

    return Task("memory dot (stateful host)", env, None, pc.GaussianSymbols(1), horizon,
                iterations, "image 8x24; 1 Gaussian; discrete; 10 steps; dense; host stateful",
                make_program=make_program)


def bandit_task(iterations: int = 400):
    """Contextual bandit (horizon 1): a noisy 8-d embedding of one of 6 contexts; a pure-JAX
    program maps the categorical symbol to action `(sigma + 2) mod 6`; reward 1 on a match."""
    import jax
    import jax.numpy as jnp

    from jaxabs import perceptor as pc

    emb = np.random.default_rng(0).normal(size=(6, 8)).astype(np.float32)
    emb /= np.linalg.norm(emb, axis=1, keepdims=True)
    emb = jnp.asarray(emb)

    def init(k):
        k1, k2 = jax.random.split(k)
        c = jax.random.randint(k1, (1,), 0, 6)
        return {"symbols": c, "noise": 0.05 * jax.random.normal(k2, (8,))}

    def step(k, z, a, t):
        return z, (jnp.reshape(a, ()) == (z["symbols"][0] + 2) % 6).astype(jnp.float32), \
            jnp.bool_(True)

    env = pc.envs.FunctionalEnv(init, step, lambda z: emb[z["symbols"][0]] + z["noise"],
                                horizon=1, name="bandit")
    return Task("contextual bandit", env, lambda s: (s[:, 0] + 2) % 6,
                pc.CategoricalSymbols((6,)), 1, iterations,
                "vector 8; 1 categorical(6); discrete; 1 step; terminal; pure JAX stateless")


def cartpole_task(iterations: int = 150):
    """Cart-pole (pure-JAX twin) observed through its state, the thesis's LQR program."""
    from jaxabs import perceptor as pc

    env = pc.envs.CartPoleTwin(pc.envs.CartPoleParams(max_steps=200), observation="state")
    return Task("cart-pole LQR (state)", env, pc.programs.lqr_jax(), pc.GaussianSymbols(4),
                200, iterations, "vector 4; 4 Gaussian; discrete; 200 steps; dense; pure JAX")


def gridworld_task(iterations: int = 2000, pixels: bool = False):
    """Grid-world go to pose through the (pure-JAX) A* program, seen as the one-hot true pose
    (quick) or as 36x32 images (`pixels`; ~0.8 s per iteration of 3 seeds on 2 CPU cores)."""
    from jaxabs import perceptor as pc

    spec = pc.envs.GridRenderSpec(cell=6, depth=5, agent_height=7, wood_height=5, margin=1,
                                  ground_top=10)
    world = pc.envs.GridWorld("go_to_pose", render_spec=spec,
                              observation="pixels" if pixels else "symbols")
    env = pc.ProgramEnv(world, pc.programs.astar_jax("go_to_pose"))
    view = "image 36x32x3" if pixels else "one-hot vector 14"
    return Task("grid world go to pose (A*)", env, None, pc.CategoricalSymbols((5, 5, 4)), 12,
                iterations, f"{view}; 3 categorical; discrete; 12 steps; dense; pure-JAX A*")


def mixed_task(iterations: int = 600):
    """16x16 image of a square / horizontal bar / vertical bar at a position; mixed symbols
    (2 Gaussian + 1 categorical); multi-discrete action [x > 0, y > 0, shape]; 8 steps."""
    import jax
    import jax.numpy as jnp

    from jaxabs import perceptor as pc

    half = jnp.array([[1.5, 1.5], [3.5, 0.75], [0.75, 3.5]], jnp.float32)  # (x, y) half sizes
    grid = jnp.arange(16, dtype=jnp.float32)

    def init(k):
        k1, k2 = jax.random.split(k)
        pos = jax.random.uniform(k1, (2,), minval=-0.8, maxval=0.8)
        shape = jax.random.randint(k2, (), 0, 3).astype(jnp.float32)
        return {"symbols": jnp.concatenate([pos, shape[None]])}

    def observe(z):
        (x, y, shape) = z["symbols"]
        cx, cy = (x + 1) / 2 * 15, (1 - (y + 1) / 2) * 15
        hx, hy = half[shape.astype(jnp.int32)]
        inside = jnp.minimum(hx + 0.5 - jnp.abs(grid[None, :] - cx),
                             hy + 0.5 - jnp.abs(grid[:, None] - cy))
        return jnp.clip(inside, 0.0, 1.0)[:, :, None]

    def step(k, z, a, t):
        truth = jnp.stack([z["symbols"][0] > 0, z["symbols"][1] > 0,
                           z["symbols"][2]]).astype(jnp.int32)
        return init(k), jnp.mean((a == truth).astype(jnp.float32)), jnp.bool_(False)

    def program(s):
        return jnp.stack([s[:, 0] > 0, s[:, 1] > 0, jnp.rint(s[:, 2])], -1).astype(jnp.int32)

    env = pc.envs.FunctionalEnv(init, step, observe, horizon=8, name="mixed")
    symbols = pc.MixedSymbols((pc.GaussianSymbols(2), pc.CategoricalSymbols((3,))))
    return Task("shapes 16x16 (mixed symbols)", env, program, symbols, 8, iterations,
                "image 16x16; 2 Gaussian + 1 categorical; multi-discrete [3]; 8 steps; dense; "
                "pure JAX")


def eight_task(iterations: int = 3000):
    """Eight real symbols seen through a fixed rotation; the program outputs them as a
    continuous 8-d action; reward per step = fraction of components within 0.25."""
    import jax
    import jax.numpy as jnp

    from jaxabs import perceptor as pc

    q = jnp.asarray(np.linalg.qr(np.random.default_rng(1).normal(size=(8, 8)))[0], jnp.float32)

    def init(k):
        return {"symbols": jax.random.uniform(k, (8,), minval=-1.0, maxval=1.0)}

    def step(k, z, a, t):
        return init(k), jnp.mean((jnp.abs(a - z["symbols"]) < 0.25).astype(jnp.float32)), \
            jnp.bool_(False)

    env = pc.envs.FunctionalEnv(init, step, lambda z: q @ z["symbols"], horizon=10,
                                name="eight")
    return Task("8 symbols, continuous action", env, lambda s: jnp.clip(s, -1.0, 1.0),
                pc.GaussianSymbols(8), 10, iterations,
                "vector 8; 8 Gaussian; continuous [8]; 10 steps; dense; pure JAX")


def reach_task(iterations: int = 1000):
    """A point must reach a target: observation [position, target]; the program moves by
    clip(sigma, +-0.3) (continuous); reward 1 only on arrival (within 0.2, ends the episode)."""
    import jax
    import jax.numpy as jnp

    from jaxabs import perceptor as pc

    def init(k):
        pos, goal = jax.random.uniform(k, (2, 2), minval=-1.0, maxval=1.0)
        return {"pos": pos, "goal": goal}

    def step(k, z, a, t):
        pos = z["pos"] + jnp.clip(a, -0.3, 0.3)
        hit = jnp.max(jnp.abs(pos - z["goal"])) < 0.2
        return {"pos": pos, "goal": z["goal"]}, hit.astype(jnp.float32), hit

    env = pc.envs.FunctionalEnv(init, step, lambda z: jnp.concatenate([z["pos"], z["goal"]]),
                                horizon=15, symbols=lambda z: z["goal"] - z["pos"], name="reach")
    return Task("reach (sparse, continuous)", env, lambda s: jnp.clip(s, -0.3, 0.3),
                pc.GaussianSymbols(2), 15, iterations,
                "vector 4; 2 Gaussian; continuous [2]; 15 steps; sparse terminal; pure JAX")


TASKS = (dot_task, memory_task, bandit_task, cartpole_task, mixed_task, eight_task, reach_task,
         gridworld_task)


def make_tasks(names: tuple[str, ...] | None = None, scale: float = 1.0) -> list[Task]:
    """The zoo's tasks (budgets scaled by `scale`), optionally only those whose function
    name (without `_task`) is in `names`."""
    out = []
    for fn in TASKS:
        short = fn.__name__.removesuffix("_task")
        if names and short not in names:
            continue
        task = fn()
        out.append(dataclasses.replace(task, iterations=max(int(task.iterations * scale), 10)))
    return out


# --- running one rule on one task ----------------------------------------------------------

def _program(task: Task):
    from jaxabs.perceptor.programs import identity

    if task.make_program is not None:
        return task.make_program()
    return identity() if task.program is None else task.program


def optimum(task: Task, episodes: int = 512, seed: int = 123) -> float:
    """Mean return of the program acting on the true symbols `info["symbols"]`."""
    import jax

    prog = _program(task)
    env = task.env

    def run(key):
        st = jax.vmap(env.reset)(jax.random.split(key, episodes))

        def body(s, _):
            nxt = jax.vmap(env.step)(s, prog(s.info["symbols"]))
            return nxt, nxt.reward * (1.0 - s.done)

        return jax.lax.scan(body, st, None, length=task.horizon)[1].sum(0).mean()

    return float(jax.jit(run)(jax.random.key(seed)))


def _windows(r: np.ndarray) -> tuple[float, float]:
    """(mean of the last 10% of iterations, best mean over a 10% window)."""
    w = max(len(r) // 10, 1)
    c = np.cumsum(np.concatenate([[0.0], r]))
    means = (c[w:] - c[:-w]) / w
    return float(r[-w:].mean()), float(means.max())


def run_task(task: Task, config, *, seeds: int = 3, seed0: int = 0, evals: int = 10,
             eval_episodes: int = 512, opt: float | None = None, log=print) -> dict:
    """Trains `seeds` perceptors (vmapped) on `task` with `config`; greedy evaluations.

    Returns a dict with per-seed curves, greedy returns at `evals` points, env steps to 95%
    of the optimum (greedy), the final greedy return, the collapse ratio and success flags.
    """
    import jax

    from jaxabs import perceptor as pc

    cfg = dataclasses.replace(config, iterations=task.iterations, episode_length=task.horizon)
    program = _program(task)
    opt = optimum(task) if opt is None else opt
    keys = jax.random.split(jax.random.key(seed0), seeds)
    states = jax.vmap(lambda k: pc.init(task.env, task.symbols, key=k, config=cfg))(keys)
    net = states.network
    step = jax.jit(jax.vmap(pc.make_iteration(task.env, program, task.symbols, cfg, net)))

    def greedy(params, key):
        traj = pc.rollout(task.env, program, net, task.symbols, params, key,
                          num_episodes=eval_episodes, episode_length=task.horizon, greedy=True)
        return traj.reward.sum(0).mean()

    greedy_fn = jax.jit(jax.vmap(greedy))
    t0 = time.perf_counter()
    states, m = step(states)
    jax.block_until_ready(m)
    compile_s = time.perf_counter() - t0
    curves, lengths = [np.asarray(m["mean_return"])], [np.asarray(m["mean_length"])]
    marks = sorted({max(int(round(task.iterations * (i + 1) / evals)), 1) for i in range(evals)})
    evals_out = []
    t_train, t_start = 0.0, time.perf_counter()
    for it in range(2, task.iterations + 1):
        t1 = time.perf_counter()
        states, m = step(states)
        curves.append(np.asarray(m["mean_return"]))
        lengths.append(np.asarray(m["mean_length"]))
        t_train += time.perf_counter() - t1
        if it in marks:
            g = np.asarray(greedy_fn(states.params, jax.random.split(jax.random.key(10_000 + it),
                                                                     seeds)))
            evals_out.append((it, g))
    if 1 in marks:
        evals_out.insert(0, (1, np.full(seeds, np.nan)))
    curves = np.stack(curves, 1)  # [seeds, iters]
    env_steps = np.cumsum(np.stack(lengths, 1) * cfg.num_episodes, 1)
    per_seed = []
    for s in range(seeds):
        last, best = _windows(curves[s])
        hit = [it for it, g in evals_out if g[s] >= 0.95 * opt]
        final = float(evals_out[-1][1][s])
        ratio = last / best if best > 0 else (1.0 if last >= best else 0.0)
        per_seed.append({
            "seed": seed0 + s, "final_greedy": final,
            "env_steps_to_95": float(env_steps[s, hit[0] - 1]) if hit else None,
            "last10_over_best10": ratio, "success": bool(final >= 0.95 * opt and ratio >= 0.95)})
    out = {"task": task.name, "axes": task.axes, "optimum": opt, "iterations": task.iterations,
           "env_step_budget": float(task.iterations * cfg.num_episodes * task.horizon),
           "seeds": per_seed, "compile_s": compile_s,
           "s_per_iteration": t_train / max(task.iterations - 1, 1),
           "wall_s": time.perf_counter() - t_start + compile_s,
           "curves": curves.tolist(), "env_steps": env_steps.tolist(),
           "greedy_evals": [[it, g.tolist()] for it, g in evals_out]}
    worst = min(per_seed, key=lambda r: r["final_greedy"])
    log(f"{task.name}: optimum {opt:.3g}; greedy " + ", ".join(
        f"{r['final_greedy']:.3g}" for r in per_seed) + "; last/best " + ", ".join(
        f"{r['last10_over_best10']:.2f}" for r in per_seed)
        + f"; worst seed {worst['seed']}; {out['s_per_iteration'] * 1e3:.0f} ms/it")
    return out


@dataclasses.dataclass(frozen=True)
class Rule:
    """A learning rule: a `TrainConfig` (sizes come from the task) and the Gaussian std floor
    to put into every task's `GaussianSymbols` (None: the library default)."""

    config: object
    std_floor: float | None = None


def rules() -> dict[str, Rule]:
    """The default, the thesis's literal rule, the previous default and the ablations."""
    from jaxabs import perceptor as pc

    d = pc.TrainConfig(verbose=False)
    rep = dataclasses.replace
    return {
        "default": Rule(d),
        "thesis (eq. 39-41)": Rule(pc.TrainConfig.thesis(verbose=False), std_floor=0.0),
        "previous default": Rule(rep(d, entropy_coef=0.0, advantage_floor=0.0,
                                     lr_end_fraction=1.0, time_baseline=False), std_floor=0.0),
        "- std floor": Rule(d, std_floor=0.0),
        "- entropy bonus": Rule(rep(d, entropy_coef=0.0)),
        "- advantage floor": Rule(rep(d, advantage_floor=0.0)),
        "- time baseline": Rule(rep(d, time_baseline=False)),
        "- lr decay": Rule(rep(d, lr_end_fraction=1.0)),
        "+ GAE(0.95)": Rule(rep(d, gae_lambda=0.95)),
        "+ 2 clipped epochs": Rule(rep(d, epochs=2)),
    }


QUICK_RULES = ("default", "thesis (eq. 39-41)")
# Quick mode (the main job's minute): four cheap tasks that still span image / vector
# observations, Gaussian / categorical symbols, discrete / continuous actions, horizons 1-15,
# dense / sparse rewards and host / JAX programs; full mode runs all eight.
QUICK_TASKS = ("dot", "bandit", "eight", "reach")


def _with_floor(task: Task, floor: float | None) -> Task:
    from jaxabs import perceptor as pc

    if floor is None:
        return task

    def fix(sym):
        if isinstance(sym, pc.GaussianSymbols):
            return dataclasses.replace(sym, std_floor=floor)
        if isinstance(sym, pc.MixedSymbols):
            return pc.MixedSymbols(tuple(fix(p) for p in sym.parts))
        return sym

    return dataclasses.replace(task, symbols=fix(task.symbols))


def run_rule(tasks: list[Task], rule: Rule, *, seeds: int = 3, log=print,
             optima=None, evals: int = 10) -> list[dict]:
    """Runs one rule on every task; returns the per-task result dicts."""
    return [run_task(_with_floor(t, rule.std_floor), rule.config, seeds=seeds, log=log,
                     evals=evals, opt=None if optima is None else optima[t.name])
            for t in tasks]


def summary_row(rule: str, res: dict) -> dict:
    seeds = res["seeds"]
    steps = [s["env_steps_to_95"] for s in seeds]
    worst = min(seeds, key=lambda r: r["final_greedy"])
    return {"rule": rule, "task": res["task"], "optimum": round(res["optimum"], 3),
            "budget_env_steps": int(res["env_step_budget"]),
            "succeeded_seeds": f"{sum(s['success'] for s in seeds)}/{len(seeds)}",
            "env_steps_to_95%(median)": (int(np.median([s for s in steps if s is not None]))
                                         if any(s is not None for s in steps) else None),
            "final_greedy(mean)": round(float(np.mean([s["final_greedy"] for s in seeds])), 3),
            "worst_seed_greedy": round(worst["final_greedy"], 3),
            "min_last10/best10": round(min(s["last10_over_best10"] for s in seeds), 3),
            "ms_per_iteration": round(res["s_per_iteration"] * 1e3, 1)}


def iteration_cost(rule_a: Rule, rule_b: Rule, *, iterations: int = 20, quick: bool = True
                   ) -> dict:
    """Seconds per `pc.train` iteration of two rules on pixel cart-pole, same run, same sizes
    (compile excluded), measured alternately to share the machine's load."""
    import jax

    from jaxabs import perceptor as pc

    t, n, feat, hidden = (100, 16, (8, 16, 16), 64) if quick else (200, 32, (16, 32, 32), 256)
    env = pc.envs.CartPoleTwin(pc.envs.CartPoleParams(max_steps=t))
    out = {}
    for label, rule in (("a", rule_a), ("b", rule_b), ("a2", rule_a), ("b2", rule_b)):
        sym = pc.GaussianSymbols(4) if rule.std_floor is None else pc.GaussianSymbols(
            4, std_floor=rule.std_floor)
        cfg = dataclasses.replace(rule.config, iterations=iterations, num_episodes=n,
                                  episode_length=t, conv_features=feat, hidden=hidden,
                                  chunk_size=iterations, verbose=False)
        _, hist = pc.train(env, pc.programs.lqr_jax(), symbols=sym, key=jax.random.key(0),
                           config=cfg)
        out[label] = float(hist["wall_s"][-1]) / iterations
    a, b = min(out["a"], out["a2"]), min(out["b"], out["b2"])
    return {"s_per_iteration_a": a, "s_per_iteration_b": b, "ratio_b_over_a": b / a,
            "sizes": f"{n} episodes x {t} steps, CNN {feat}, hidden {hidden}"}


def run_zoo(out_dir: Path, *, rule_names=QUICK_RULES, task_names=None, scale: float = 1.0,
            seeds: int = 3, log=print, timing: bool = True, evals: int = 10) -> dict:
    """Runs the named rules on the zoo; writes `out_dir/perceptor-zoo_full.json`; returns the
    suite's result dict (metrics, tables, notes)."""
    tasks = make_tasks(task_names, scale=scale)
    optima = {t.name: optimum(t) for t in tasks}
    all_rules = rules()
    unknown = [r for r in rule_names if r not in all_rules]
    if unknown:
        raise ValueError(f"run_zoo: unknown rules {unknown}; known: {list(all_rules)}")
    results, tables, metrics = {}, {"zoo": [], "ablation": []}, {}
    for name in rule_names:
        results[name] = run_rule(tasks, all_rules[name], seeds=seeds, log=log, optima=optima,
                                 evals=evals)
        rows = [summary_row(name, r) for r in results[name]]
        ok = sum(s["success"] for r in results[name] for s in r["seeds"])
        total = sum(len(r["seeds"]) for r in results[name])
        metrics[f"{name}_success_fraction"] = ok / total
        tables["zoo" if name == "default" else "ablation"] += rows
        tables["ablation"].append({"rule": name, "task": "ALL", "succeeded_seeds":
                                   f"{ok}/{total}", "final_greedy(mean)": round(float(np.mean(
                                       [r["final_greedy(mean)"] / max(r["optimum"], 1e-9)
                                        for r in rows])), 3)})
    notes = ["success: greedy >= 95% of the optimum (program on the true symbols) after the "
             "budget, over 512 greedy episodes, and last-10% mean >= 95% of the best 10% window; "
             "'final_greedy(mean)' on the ALL rows is the mean fraction of the optimum"]
    if timing:
        tm = iteration_cost(all_rules["previous default"], all_rules["default"])
        metrics["default_over_previous_s_per_iteration"] = tm["ratio_b_over_a"]
        tables["timing"] = [{"rule": "previous default", "s_per_iteration":
                             tm["s_per_iteration_a"], "sizes": tm["sizes"]},
                            {"rule": "default", "s_per_iteration": tm["s_per_iteration_b"],
                             "ratio": tm["ratio_b_over_a"]}]
    path = Path(out_dir) / "perceptor-zoo_full.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(results))
    notes.append(f"full per-seed curves and evaluations: {path.name}")
    return {"metrics": metrics, "tables": tables, "notes": notes}


@register("perceptor-zoo", cost=57, thesis="sec. 4.4 (Alg. 3), issue 23",
          description="Perceptor gradients with the library defaults on 8 env x program pairs "
          "(images/vectors, Gaussian/categorical/mixed symbols, discrete/continuous/multi-"
          "discrete actions, horizons 1-200, dense/sparse rewards, host/JAX, stateful), 3 "
          "seeds (quick mode: 4 of the tasks); full mode adds the thesis's literal rule and "
          "every ablation.",
          settings={
              "rules": Setting("default", "", "comma list of rules (empty: every rule)"),
              "tasks": Setting(",".join(QUICK_TASKS), "", "comma list of task short names "
                               "(empty: all)"),
              "scale": Setting(1.0, 2.0, "iteration-budget scale"),
              "seeds": Setting(3, 3, "seeds per task (vmapped)"),
              "timing": Setting(False, True, "measure the cost per iteration against the "
                                "previous default"),
              "evals": Setting(4, 10, "greedy evaluations (512 episodes each) per run"),
          })
def run(ctx):
    s = ctx.settings
    names = tuple(r for r in s["rules"].split(",") if r) or tuple(rules())
    return run_zoo(ctx.out_dir, rule_names=names, scale=s["scale"], seeds=s["seeds"],
                   task_names=tuple(t for t in s["tasks"].split(",") if t) or None,
                   timing=s["timing"], evals=s["evals"], log=ctx.log)


def main(argv=None) -> int:
    import argparse

    p = argparse.ArgumentParser(prog="python -m benchmarks.suites.perceptor_zoo",
                                description="Run chosen rules of the perceptor zoo.")
    p.add_argument("out", type=Path)
    p.add_argument("--rules", default=",".join(QUICK_RULES),
                   help=f"comma list of: {', '.join(rules())}")
    p.add_argument("--tasks", default="", help="comma list of task short names (default all)")
    p.add_argument("--scale", type=float, default=1.0, help="budget scale")
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--no-timing", action="store_true")
    p.add_argument("--evals", type=int, default=10, help="greedy evaluations per run")
    a = p.parse_args(argv)
    res = run_zoo(a.out, rule_names=tuple(r for r in a.rules.split(",") if r),
                  task_names=tuple(t for t in a.tasks.split(",") if t) or None, scale=a.scale,
                  seeds=a.seeds, timing=not a.no_timing, evals=a.evals)
    (a.out / "perceptor-zoo_tables.json").write_text(json.dumps(res, indent=1))
    for title, rows in res["tables"].items():
        print(title)
        for r in rows:
            print("  ", r)
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(main())
