"""Suite `loop`: demonstrations -> program (pi-machine) -> perceptor, on cart-pole (issue 28).

Cart-pole with a continuous force (`pc.envs.CartPoleTwin(force="continuous")`), observed
through its true state (quick: the fast variant) or through 4 stacked 32x128 frames
(`--set pixels=true`, the real task; the full default). The expert is the thesis's LQR
control law `u = -K s` on the true state. In one run, at the same env-step budget:

1. (a) the program induced (`loop.induce`, `+` and `*`) from D demonstrations on the true
   state, checked on 1000 episodes of the true state (and from 1 demonstration);
2. (b) a perceptor trained through it with `pc.train` (defaults, from the observations),
   against the perceptor trained through the hand-written LQR (same key, same config);
3. (c) the joint loop from observations only (`loop.run` without symbols): rounds of
   perceive -> induce -> train through the program (reward + agreement with the expert),
   starting from the autoencoder-pretrained perceptor;
4. baselines: behaviour cloning (the same network, its head the action, on the same
   demonstrations, as many updates as the loop) and, with `ppo`, PPO at the same env steps.

Returns are greedy (the symbols' mode) over `eval_episodes` episodes of `horizon` steps.

References: thesis ch. 4-5, sec. 6.2.2; issue 28.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from benchmarks import Setting, register

NAMES = ("x", "x_dot", "theta", "theta_dot")


def _greedy(env, program, state, key, n, t):
    from jaxabs import loop

    return loop.evaluate(env, program, state, key=key, num_episodes=n, episode_length=t)


def _true_state_returns(env, program, key, n):
    """Returns of `program(true state)` over n episodes of the env's horizon."""
    import jax

    t = env.max_episode_steps

    def episode(k):
        s = env.reset(k)

        def body(s, _):
            nxt = env.step(s, program(s.info["symbols"][None])[0])
            return nxt, nxt.reward * (1.0 - s.done.astype(np.float32))

        return jax.lax.scan(body, s, None, length=t)[1].sum()

    return np.asarray(jax.jit(jax.vmap(episode))(jax.random.split(key, n)))


@register("loop", cost=27, thesis="sec. 6.2.2 (future work), ch. 4-5; issue 28",
          description="Closing the loop on cart-pole: LQR demonstrations -> induced linear "
          "controller (pi-machine) -> perceptor trained through it (pm.to_jax + pc.train); "
          "the joint loop from observations only; behaviour cloning (and PPO) at the same "
          "budget.",
          settings={
              "pixels": Setting(False, True, "pixel observations (else the true state)"),
              "demos": Setting(10, 10, "demonstrations D (LQR on the true state)"),
              "horizon": Setting(100, 200, "episode length (and demonstration length)"),
              "episodes": Setting(16, 32, "episodes per perceptor-gradient iteration"),
              "iterations": Setting(40, 150, "pc.train iterations of (b) and the LQR reference"),
              "rounds": Setting(2, 3, "joint-loop rounds"),
              "round_iterations": Setting(20, 50, "updates per joint-loop round"),
              "agreement_steps": Setting(300, 1000, "agreement-only updates per round (and "
                                         "x rounds for behaviour cloning)"),
              "induce_iterations": Setting(5, 5, "search iterations per joint-loop round"),
              "pretrain_steps": Setting(0, 1500, "autoencoder steps of the joint loop's start"),
              "hidden": Setting(64, 256, "network width"),
              "conv": Setting("8,16,16", "16,32,32", "conv features (pixels)"),
              "eval_episodes": Setting(100, 200, "greedy evaluation episodes"),
              "check_episodes": Setting(1000, 1000, "true-state episodes of the program check"),
              "ppo": Setting(False, True, "run PPO at the same env steps"),
              "figure": Setting(True, True, "plot the joint loop's rounds"),
              "gridworld": Setting(False, True, "grid world go to pose: what the DSL expresses"),
          })
def run(ctx):
    import jax

    from jaxabs import loop
    from jaxabs import perceptor as pc
    from jaxabs import pimachine as pm

    st = ctx.settings
    T, N, D = st["horizon"], st["episodes"], st["demos"]
    obs_kind = "pixels" if st["pixels"] else "state"
    params = pc.envs.CartPoleParams(max_steps=T)
    env = pc.envs.CartPoleTwin(params, observation=obs_kind, force="continuous")
    truth_env = pc.envs.CartPoleTwin(pc.envs.CartPoleParams(max_steps=200),
                                     observation="state", force="continuous")
    expert = pc.programs.lqr_force_jax()
    spec = pm.Spec(actions={"force": 1}, functions=loop.LINEAR)
    feat = tuple(int(f) for f in st["conv"].split(","))
    tcfg = pc.TrainConfig(iterations=st["iterations"], num_episodes=N, episode_length=T,
                          hidden=st["hidden"], conv_features=feat, verbose=False)
    metrics, notes, tables, timings = {}, [], {}, {}
    ctx.log(f"device {jax.devices()[0].device_kind}; observations {obs_kind}; settings {st}")

    t0 = time.perf_counter()
    demos = loop.collect(env, expert, key=jax.random.key(0), num=D, length=T)
    demo_steps = int(demos["mask"].sum())
    timings["collect"] = {"run_s": time.perf_counter() - t0}

    # 1. (a) the program induced on the true state, checked on 1000 true-state episodes
    rows_a = []
    lqr_true = _true_state_returns(truth_env, expert, jax.random.key(7), st["check_episodes"])
    for d in sorted({1, D}):
        sub = {k: v[:d] for k, v in demos.items()}
        t0 = time.perf_counter()
        res = loop.induce(sub, spec, key=jax.random.key(1), variables=NAMES)
        secs = time.perf_counter() - t0
        fn = pm.to_jax(res.program, NAMES)
        ret = _true_state_returns(truth_env, fn, jax.random.key(7), st["check_episodes"])
        rows_a.append({"method": "induced program on the true state", "demos": d,
                       "program": str(res.program), "mean_return": float(ret.mean()),
                       "balanced_frac": float(np.mean(ret >= 200.0)),
                       "episodes": len(ret), "induce_s": secs})
        ctx.log(f"(a) D={d}: {res.program} ({secs:.1f}s) balances {np.mean(ret >= 200):.3f}")
        if d == D:
            induced, induced_fn = res.program, fn
    rows_a.append({"method": "hand-written LQR on the true state", "demos": 0,
                   "program": "u = -K s, K = " + str(pc.programs.THESIS_K.tolist()),
                   "mean_return": float(lqr_true.mean()),
                   "balanced_frac": float(np.mean(lqr_true >= 200.0)), "episodes": len(lqr_true),
                   "induce_s": 0.0})
    tables["(a) induced program on the true state (1000 episodes of 200 steps)"] = rows_a
    metrics["induced_balanced_frac"] = rows_a[-2]["balanced_frac"]
    metrics["induced_program_demos"] = D

    # 2. (b) a perceptor through the induced program vs through the hand-written LQR
    rows = []
    runs = {}
    for label, prog in (("perceptor through the induced program", induced_fn),
                        ("perceptor through the hand-written LQR", expert)):
        t0 = time.perf_counter()
        state, hist = pc.train(env, prog, symbols=pc.GaussianSymbols(4),
                               key=jax.random.key(2), config=tcfg)
        ret = _greedy(env, prog, state, jax.random.key(3), st["eval_episodes"], T)
        runs[label] = hist
        rows.append({"method": label, "demos": D if "induced" in label else 0,
                     "program": str(induced) if "induced" in label else "lqr_force_jax(K)",
                     "mean_return": float(ret.mean()),
                     "env_steps": float(hist["env_steps"][-1]),
                     "wall_s": time.perf_counter() - t0})
        ctx.log(f"(b) {label}: {ret.mean():.1f} at {hist['env_steps'][-1]:.0f} env steps")
    ratio = rows[0]["mean_return"] / max(rows[1]["mean_return"], 1e-9)
    metrics["induced_over_handwritten_return"] = ratio

    # 3. (c) the joint loop from observations only
    no_sym = {k: v for k, v in demos.items() if k != "symbols"}
    rcfg = dataclasses.replace(tcfg, iterations=st["round_iterations"])
    pcfg = loop.PerceptorConfig(train=rcfg, pretrain_steps=st["pretrain_steps"],
                                agreement_steps=st["agreement_steps"])
    lcfg = loop.LoopConfig(rounds=st["rounds"], perceptor=pcfg, eval_episodes=st["eval_episodes"],
                           induce_iterations=st["induce_iterations"])
    t0 = time.perf_counter()
    res = loop.run(env, no_sym, spec, symbols=pc.GaussianSymbols(4), key=jax.random.key(4),
                   config=lcfg)
    loop_s = time.perf_counter() - t0
    rounds = [{k: v for k, v in h.items() if not isinstance(v, np.ndarray)}
              for h in res.history]
    tables["(c) joint loop, per round"] = rounds
    last = res.history[-1]
    final = _greedy(env, res.program_fn, res.state, jax.random.key(3), st["eval_episodes"], T)
    rows.append({"method": "joint loop (observations only)", "demos": D,
                 "program": last["program"], "mean_return": float(final.mean()),
                 "env_steps": last["env_steps"], "wall_s": loop_s})
    metrics["joint_loop_return"] = float(final.mean())
    ctx.log(f"(c) joint loop: {final.mean():.1f} ({loop_s:.0f}s); program {last['program']}")

    # 4. baselines: behaviour cloning with the same network and updates; PPO
    updates = st["rounds"] * (st["round_iterations"] + st["agreement_steps"])
    bc_cfg = loop.PerceptorConfig(train=dataclasses.replace(tcfg, iterations=0),
                                  pretrain_steps=0, reward_coef=0.0, agreement_steps=updates)
    action = lambda s: s[:, 0]  # noqa: E731  the network's head is the force itself
    t0 = time.perf_counter()
    bc0 = loop.pretrain(env, no_sym, symbols=pc.GaussianSymbols(1), key=jax.random.key(5),
                        config=bc_cfg)
    bc, _ = loop.train_perceptor(env, action, no_sym, state=bc0, key=jax.random.key(6),
                                 config=bc_cfg)
    ret = _greedy(env, action, bc, jax.random.key(3), st["eval_episodes"], T)
    rows.append({"method": "behaviour cloning (same network)", "demos": D,
                 "program": "network head = force", "mean_return": float(ret.mean()),
                 "env_steps": 0.0, "wall_s": time.perf_counter() - t0})
    metrics["bc_return"] = float(ret.mean())
    ctx.log(f"BC: {ret.mean():.1f}")
    if st["ppo"]:
        steps = rows[1]["env_steps"]
        iters = max(int(round(steps / (N * T))), 1)
        t0 = time.perf_counter()
        ppo, hist = pc.train_ppo(env, action, symbols=pc.GaussianSymbols(1),
                                 key=jax.random.key(2), config=pc.PPOConfig(
                                     iterations=iters, num_episodes=N, episode_length=T,
                                     hidden=st["hidden"], conv_features=feat, verbose=False))
        ret = _greedy(env, action, ppo, jax.random.key(3), st["eval_episodes"], T)
        rows.append({"method": "PPO (Gaussian force)", "demos": 0, "program": "none",
                     "mean_return": float(ret.mean()),
                     "env_steps": float(hist["env_steps"][-1]),
                     "wall_s": time.perf_counter() - t0})
        metrics["ppo_return"] = float(ret.mean())
    tables[f"cart-pole ({obs_kind}), greedy return over {st['eval_episodes']} episodes of "
           f"{T} steps"] = rows

    notes.append(f"Demonstrations: {D} LQR episodes of {T} steps ({demo_steps} steps) on the "
                 "true state; the expert's force is the observed action.")
    notes.append(f"Induced program (D={D}): {induced}")
    notes.append(f"Joint loop's last program (on perceived z): {last['program']}")
    if st["figure"]:
        _figure(ctx, res.history, rows, T)
    if st["gridworld"]:
        grid_rows, grid_notes = _gridworld(ctx, st["demos"], st["check_episodes"])
        tables["grid world go to pose: per-step programs of (pose, goal) from A* demos"] = \
            grid_rows
        notes.extend(grid_notes)
        metrics["gridworld_induced_over_optimum"] = grid_rows[0]["return_over_optimum"]
    return {"metrics": metrics, "tables": tables, "notes": notes, "timings": timings,
            "headline": [{"result": f"cart-pole ({obs_kind}): induced program balances",
                          "jaxabs": f"{metrics['induced_balanced_frac']:.1%} of "
                          f"{st['check_episodes']} from {D} demos",
                          "baseline": "hand-written LQR "
                          f"{rows_a[-1]['balanced_frac']:.1%}", "thesis": "future work"},
                         {"result": f"cart-pole ({obs_kind}): joint loop return",
                          "jaxabs": f"{metrics['joint_loop_return']:.1f}",
                          "baseline": f"BC {metrics['bc_return']:.1f}",
                          "thesis": "future work"}]}


GRID_NAMES = ("x", "y", "h", "gx", "gy", "gh")


def _gridworld(ctx, num_demos, episodes):
    """A* demonstrations of go to pose -> a per-step program of (pose, goal) whose real
    value, rounded and clipped, is the action index; greedy return against the optimum."""
    import jax
    import jax.numpy as jnp

    from jaxabs import loop
    from jaxabs import perceptor as pc
    from jaxabs import pimachine as pm

    env = pc.envs.GridWorld("go_to_pose", observation="symbols")
    expert = pc.programs.astar_jax("go_to_pose")
    t = env.max_episode_steps if hasattr(env, "max_episode_steps") else 12

    def rows(s):
        return jnp.concatenate([s.info["symbols"], s.info["goal"]], -1).astype(jnp.float32)

    def roll(program, key, n):
        s = jax.vmap(env.reset)(jax.random.split(key, n))

        def body(s, _):
            r = rows(s)
            a = program(r)
            nxt = jax.vmap(env.step)(s, a)
            return nxt, (r, a, nxt.reward * (1.0 - s.done.astype(jnp.float32)),
                         1.0 - s.done.astype(jnp.float32))

        return jax.lax.scan(body, s, None, length=t)[1]

    r, a, _, m = jax.jit(lambda k: roll(expert, k, num_demos))(jax.random.key(11))
    sw = lambda x: np.swapaxes(np.asarray(x), 0, 1)  # noqa: E731
    demos = {"observations": sw(r), "actions": sw(a).astype(np.float32), "symbols": sw(r),
             "mask": sw(m)}
    opt = pc.envs.OPTIMAL_RETURN_GO_TO_POSE
    out, notes = [], []
    for label, fs in (("+ - *", pm.THESIS_FUNCTIONS), ("SR set (+ - * / sin cos exp log ...)",
                                                      pm.SR_FUNCTIONS)):
        spec = pm.Spec(actions={"act": 1}, functions=fs)
        t0 = time.perf_counter()
        res = loop.induce(demos, spec, key=jax.random.key(12), variables=GRID_NAMES,
                          max_iterations=20, max_seconds=30.0,
                          search=pm.BatchedSearch(wrap_partners="all", max_nonlinear=64))
        secs = time.perf_counter() - t0
        fn = pm.to_jax(res.program, GRID_NAMES, functions=fs)
        act = lambda x, fn=fn: jnp.clip(jnp.round(fn(x)), 0, 6).astype(jnp.int32)  # noqa: E731
        flat = loop.flatten(demos)
        agree = float(np.mean(np.asarray(act(jnp.asarray(flat["symbols"])))
                              == flat["actions"].astype(np.int32)))
        _, _, rew, _ = jax.jit(lambda k, act=act: roll(act, k, episodes))(jax.random.key(13))
        ret = float(np.asarray(rew).sum(0).mean())
        out.append({"method": f"induced per-step program ({label}), round+clip", "demos":
                    num_demos, "program": str(res.program.rounded(3)),
                    "action_agreement": agree, "mean_return": ret,
                    "return_over_optimum": ret / opt, "induce_s": secs})
        ctx.log(f"grid world ({label}): {res.program.rounded(3)}: agreement {agree:.2f}, "
                f"return {ret:.2f} ({ret / opt:.0%} of optimum)")
    _, _, rew, _ = jax.jit(lambda k: roll(expert, k, episodes))(jax.random.key(13))
    out.append({"method": "A* (the expert)", "demos": 0, "program": "pc.programs.astar_jax",
                "action_agreement": 1.0, "mean_return": float(np.asarray(rew).sum(0).mean()),
                "return_over_optimum": float(np.asarray(rew).sum(0).mean()) / opt,
                "induce_s": 0.0})
    notes.append("Grid world: a per-step program has one action and no conditional, so an "
                 "A* policy (a choice among 7 discrete actions by comparisons of pose and goal) "
                 "is not expressible; the best real-valued law, rounded to an action index, is "
                 "what the table measures.")
    return out, notes


def _figure(ctx, history, rows, T):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(11, 4))
    start = 0
    for i, h in enumerate(history):
        c = np.asarray(h["agreement_curve"])
        ax0.plot(np.arange(start, start + len(c)), c, color="C0",
                 label="agreement-only updates" if i == 0 else None)
        start += len(c)
        m = np.asarray(h["mixed_agreement"])
        ax0.plot(np.arange(start, start + len(m)), m, color="C1",
                 label="reward + agreement updates" if i == 0 else None)
        start += len(m)
        ax0.axvline(start, color="0.8", lw=0.8)
    ax0.set_yscale("log")
    ax0.set_xlabel("update (rounds separated by grey lines)")
    ax0.set_ylabel("action error through the program (relative MSE)")
    ax0.set_title("joint loop: training through each round's program")
    ax0.legend(fontsize=7)
    r = np.arange(len(history))
    ax1.plot(r, [h["return_before"] for h in history], "o--", label="greedy, before training")
    ax1.plot(r, [h["return_after"] for h in history], "o-", label="greedy, after training")
    ax1.plot(r, [h["fit_error"] * T for h in history], "s:",
             label=f"induced program's fit error on perceived z (x{T})")
    for j, row in enumerate(x for x in rows if "hand-written" in x["method"]
                            or "cloning" in x["method"]):
        ax1.axhline(row["mean_return"], ls="-.", lw=0.9, color=f"C{3 + j}",
                    label=f"{row['method']} ({row['mean_return']:.0f})")
    ax1.set_xlabel("round")
    ax1.set_ylabel("return")
    ax1.set_xticks(r)
    ax1.legend(fontsize=7)
    ax1.set_title("per round: perceive -> induce -> train")
    fig.tight_layout()
    ctx.savefig(fig, "joint_loop_rounds")
