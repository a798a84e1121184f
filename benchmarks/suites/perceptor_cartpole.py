"""perceptor-cartpole: perceptor gradients vs policy gradients vs PPO from pixels (Fig. 25),
env throughput, and the latent analysis against a beta-VAE (Fig. 26).

Quick mode uses the pure-JAX twin with 100-step episodes and small batches, and learns
from the true state (`--set observation=pixels` for pixels): from pixels no method rises
above chance within a 2-core CPU's minutes (60 iterations of 16 episodes stay at 22-24;
the thesis needs 3000), so quick mode shows the three methods learning on the same network
and batch, and the pixel comparison is full mode's and `benchmarks.cartpole_long`'s. The
throughput rows always render pixels. Full mode uses 200-step episodes, the thesis's
horizon, larger batches, and adds a perceptor run on the Brax/MJX env.
Sizes are the suite's settings (`--set iters=300`; `python -m benchmarks perceptor-cartpole
--help` lists them with their quick and full values).
"""

from __future__ import annotations

import time

import numpy as np

from benchmarks import Setting, register

# Quick mode is part of the main job's 5 minutes (issue 26): the PPO-update perceptor is a
# full-mode run, and learning is from the true state (150 iterations there cost what 10 from
# pixels do; all three methods reach 97.5 of 100 within them, 2026-12-18).
QUICK = dict(episode_length=100, episodes=16, iters=150, pg_iters=150, ppo_iters=150, ppo_epochs=2,
             ppo_p_iters=0, lr="3e-3", pg_lr=3e-3, ppo_lr=1e-3, feat="8,16,16", hidden=64,
             tp_batch="128", tp_steps=50, vae_episodes=4, vae_steps=40, mjx_iters=0, chunk=10,
             min_log_std=-1.0, observation="state")
FULL = dict(episode_length=200, episodes=32, iters=300, pg_iters=250, ppo_iters=150, ppo_epochs=4,
            ppo_p_iters=150, lr="1e-3,3e-3", pg_lr=1e-3, ppo_lr=5e-4, feat="16,32,32",
            hidden=256, tp_batch="1024,8192", tp_steps=200, vae_episodes=50, vae_steps=2000,
            mjx_iters=200, chunk=10, min_log_std=-1.0, observation="pixels")


_HELP = dict(episode_length="steps per episode", episodes="episodes per iteration",
             iters="perceptor iterations", pg_iters="policy-gradient iterations",
             ppo_iters="PPO iterations", ppo_epochs="PPO epochs per batch",
             ppo_p_iters="iterations of the perceptor with the PPO update (0: skip)",
             lr="comma list of perceptor learning rates (one run each)",
             pg_lr="policy-gradient learning rate", ppo_lr="PPO learning rate",
             feat="comma list of CNN features", hidden="hidden units",
             tp_batch="comma list of throughput batch sizes", tp_steps="throughput steps",
             vae_episodes="episodes of the latent analysis", vae_steps="beta-VAE fit steps",
             mjx_iters="perceptor iterations on the MJX env (0: skip)",
             chunk="iterations per jitted chunk", min_log_std="log-std floor of the symbols",
             observation="what the learning runs observe: 'pixels' or 'state' (the true "
                         "state; no beta-VAE then)")
SETTINGS = {k: Setting(v, FULL[k], _HELP[k]) for k, v in QUICK.items()}


def _first_reach(hist: dict, threshold: float) -> dict:
    r = np.asarray(hist["mean_return"])
    hit = np.nonzero(r >= threshold)[0]
    if len(hit) == 0:
        return {"iterations": None, "env_steps": None, "wall_s": None}
    i = int(hit[0])
    return {"iterations": i + 1, "env_steps": float(hist["env_steps"][i]),
            "wall_s": float(hist["wall_s"][i])}


def _throughput(ctx, env, host: bool, batch: int, steps: int) -> dict:
    import jax

    from jaxabs import perceptor as pc

    prog = pc.programs.lqr() if host else pc.programs.lqr_jax()

    def run(key):
        st = jax.vmap(env.reset)(jax.random.split(key, batch))

        def body(s, _):
            s = jax.vmap(env.step)(s, prog(s.info["symbols"]))
            return s, s.obs[:, :, :, -1].mean()

        return jax.lax.scan(body, st, None, length=steps)[1].sum()

    _, t = ctx.time_jitted(run, jax.random.key(0), repeats=2, min_time=0.05)
    return {"steps_per_s": batch * steps / t["run_s"], "compile_s": t["compile_s"],
            "run_s": t["run_s"]}


def _collect(env, state, key, episodes, length):
    """Sampled episodes of a trained perceptor: obs, truth, mask (flattened to valid steps)."""
    import jax

    from jaxabs import perceptor as pc

    traj = jax.jit(lambda p, k: pc.rollout(env, pc.programs.lqr_jax(), state.network,
                                           state.symbols, p, k, num_episodes=episodes,
                                           episode_length=length))(state.params, key)
    return jax.device_get(traj)


@register("perceptor-cartpole", cost=151, thesis="Fig. 25, Fig. 26, sec. 4.5.1",
          description="Cart-pole from pixels: perceptor gradients (LQR program) vs policy "
          "gradients vs PPO; env throughput (pure-JAX twin, MJX, host callback); latent "
          "alignment R^2/DCI vs a beta-VAE.", settings=SETTINGS)
def run(ctx):
    import jax
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from jaxabs import perceptor as pc

    sz = dict(ctx.settings)
    T, N = sz["episode_length"], sz["episodes"]
    feat = tuple(int(f) for f in sz["feat"].split(","))
    threshold = 195.0 * T / 200.0
    params = pc.envs.CartPoleParams(max_steps=T)
    if sz["observation"] not in ("pixels", "state"):
        raise ValueError(f"benchmark suite 'perceptor-cartpole': setting 'observation' must be "
                         f"'pixels' or 'state', got {sz['observation']!r}.")
    pixels = sz["observation"] == "pixels"
    twin = pc.envs.CartPoleTwin(params)  # rendered: the throughput rows
    learn_env = twin if pixels else pc.envs.CartPoleTwin(params, observation="state")
    table, timings, notes, metrics = [], {}, [], {}
    ctx.log(f"sizes: {sz}; device {jax.devices()[0].device_kind}")

    # 1. Env throughput (rendered steps/s), pure-JAX LQR vs host-callback LQR. The first batch
    # size is the one the host-callback cost is quoted at; larger ones show the env's peak.
    mjx = pc.envs.CartPole(params)
    tp_batches = [int(b) for b in str(sz["tp_batch"]).split(",")]
    for b_i, batch in enumerate(tp_batches):
        for name, env in (("twin", twin), ("mjx", mjx)):
            for host in (False, True):
                tp = _throughput(ctx, env, host, batch, sz["tp_steps"])
                label = f"throughput/{name}/{'host' if host else 'jax'}/B{batch}"
                timings[label] = tp
                kind = "host" if host else "jax"
                if b_i == 0:
                    metrics[f"steps_per_s_{name}_{kind}"] = tp["steps_per_s"]
                best = f"peak_steps_per_s_{name}_{kind}"
                metrics[best] = max(metrics.get(best, 0.0), tp["steps_per_s"])
                table.append({"experiment": "throughput", "env": name,
                              "program": "LQR host callback" if host else "LQR pure JAX",
                              "batch": batch, "steps_per_s": tp["steps_per_s"],
                              "compile_s": tp["compile_s"]})
                ctx.log(f"{label}: {tp['steps_per_s']:.3e} steps/s")
    for name in ("twin", "mjx"):
        metrics[f"host_over_jax_cost_{name}"] = (metrics[f"steps_per_s_{name}_jax"]
                                                 / metrics[f"steps_per_s_{name}_host"])

    # 2. Learning curves (Fig. 25): same env, episodes, horizon and network.
    common = dict(num_episodes=N, episode_length=T, conv_features=feat, hidden=sz["hidden"],
                  chunk_size=sz["chunk"], verbose=False)
    runs = {}
    # Symbols: 4 Gaussians; the std floor keeps 1/std^2 in the score bounded (the LQR's sign
    # is scale invariant, so the perceptor can still become deterministic by scaling mu).
    symbols = pc.GaussianSymbols(4, min_log_std=sz["min_log_std"])
    lrs = [float(v) for v in str(sz["lr"]).split(",")]
    for i, lr in enumerate(lrs):
        t0 = time.perf_counter()
        name = "perceptor (LQR)" + ("" if i == 0 else f", lr {lr:g}")
        runs[name] = pc.train(
            learn_env, pc.programs.lqr_jax(), symbols=symbols, key=jax.random.key(0),
            config=pc.TrainConfig(iterations=sz["iters"], learning_rate=lr, **common))
        ctx.log(f"{name} done in {time.perf_counter() - t0:.1f}s")
    t0 = time.perf_counter()
    runs["policy gradients (sigmoid layer)"] = pc.train(
        learn_env, None, symbols=pc.CategoricalSymbols((2,)), key=jax.random.key(0),
        config=pc.TrainConfig(iterations=sz["pg_iters"], learning_rate=sz["pg_lr"], **common))
    ctx.log(f"policy gradients done in {time.perf_counter() - t0:.1f}s")
    t0 = time.perf_counter()
    runs["PPO"] = pc.train_ppo(learn_env, key=jax.random.key(0), config=pc.PPOConfig(
        iterations=sz["ppo_iters"], learning_rate=sz["ppo_lr"], epochs=sz["ppo_epochs"], **common))
    ctx.log(f"PPO done in {time.perf_counter() - t0:.1f}s")
    if sz["ppo_p_iters"] > 0:
        # The same PPO update on the perceptor's symbol likelihood through the LQR program:
        # separates what the program's structure buys from what the optimiser does.
        t0 = time.perf_counter()
        runs["perceptor (LQR), PPO update"] = pc.train_ppo(
            learn_env, pc.programs.lqr_jax(), symbols=symbols, key=jax.random.key(0),
            config=pc.PPOConfig(iterations=sz["ppo_p_iters"], learning_rate=sz["ppo_lr"],
                                epochs=sz["ppo_epochs"], ent_coef=0.0, **common))
        ctx.log(f"perceptor with the PPO update done in {time.perf_counter() - t0:.1f}s")
    if sz["mjx_iters"] > 0 and pixels:
        t0 = time.perf_counter()
        runs["perceptor (LQR), MJX env"] = pc.train(
            mjx, pc.programs.lqr(), symbols=symbols, key=jax.random.key(0),
            config=pc.TrainConfig(iterations=sz["mjx_iters"], learning_rate=lrs[0], **common))
        ctx.log(f"perceptor on MJX (host LQR) done in {time.perf_counter() - t0:.1f}s")

    # Oracle: the LQR program on the true state.
    state_twin = pc.envs.CartPoleTwin(params, observation="state")  # no rendering
    oracle = jax.jit(jax.vmap(lambda k: jax.lax.scan(
        lambda s, _: (lambda n: (n, n.reward))(state_twin.step(s, pc.programs.lqr_jax()(
            s.info["symbols"][None])[0])), state_twin.reset(k), None, length=T)[1].sum()))(
        jax.random.split(jax.random.key(1), 64))
    metrics["oracle_lqr_mean_return"] = float(np.mean(oracle))

    reach = {}
    for name, (_, hist) in runs.items():
        r = np.asarray(hist["mean_return"])
        reach[name] = _first_reach(hist, threshold)
        row = {"experiment": "learning", "method": name, "iterations": len(r),
               "final_mean_return(last10)": float(r[-10:].mean()),
               "max_mean_return": float(r.max()),
               f"iters_to_{threshold:g}": reach[name]["iterations"],
               f"env_steps_to_{threshold:g}": reach[name]["env_steps"],
               f"wall_s_to_{threshold:g}": reach[name]["wall_s"],
               "compile_s": float(hist["compile_s"]), "train_s": float(hist["wall_s"][-1]),
               "s_per_iter": float(hist["wall_s"][-1]) / len(r)}
        table.append(row)
        key = name.split(" ")[0].lower() + ("_mjx" if "MJX" in name else "") + (
            "_ppo_update" if "PPO update" in name else "") + (
            "_lr" + name.split("lr ")[1] if "lr " in name else "")
        metrics[f"{key}_final_return"] = row["final_mean_return(last10)"]
        metrics[f"{key}_env_steps_to_threshold"] = reach[name]["env_steps"]
        metrics[f"{key}_wall_s_to_threshold"] = reach[name]["wall_s"]
    p_steps = reach["perceptor (LQR)"]["env_steps"]
    metrics["perceptor_best_env_steps_to_threshold"] = min(
        (v["env_steps"] for n, v in reach.items() if n.startswith("perceptor") and v["env_steps"]),
        default=None)
    for other, k in (("policy gradients (sigmoid layer)", "pg"), ("PPO", "ppo")):
        o = reach[other]["env_steps"]
        metrics[f"env_step_ratio_{k}_over_perceptor"] = (
            (o / p_steps) if (o and p_steps) else None)
    if "perceptor (LQR), PPO update" in reach:
        o, p = reach["PPO"]["env_steps"], reach["perceptor (LQR), PPO update"]["env_steps"]
        metrics["env_step_ratio_ppo_over_perceptor_ppo_update"] = (o / p) if (o and p) else None
    metrics["threshold"] = threshold

    fig, axes = plt.subplots(1, 2, figsize=(12, 4))
    for name, (_, hist) in runs.items():
        r = np.asarray(hist["mean_return"])
        axes[0].plot(hist["iteration"], r, label=name, lw=1)
        axes[1].plot(hist["env_steps"], r, label=name, lw=1)
    for ax, xl in zip(axes, ("iteration", "env steps (transitions)"), strict=True):
        ax.axhline(threshold, color="k", ls=":", lw=0.8)
        ax.axhline(metrics["oracle_lqr_mean_return"], color="gray", ls="--", lw=0.8,
                   label="oracle LQR on true state")
        ax.set_xlabel(xl)
        ax.set_ylabel(f"mean return ({N} episodes, max {T})")
        ax.legend(fontsize=7)
    axes[0].set_title("Cart-pole from pixels (Fig. 25)" if pixels else
                      "Cart-pole from the true state (quick mode; Fig. 25 is from pixels)")
    ctx.savefig(fig, "learning_curves")

    # 3. Latent analysis (sec. 4.5.1.5, Fig. 26).
    best = max((n for n in runs if n.startswith("perceptor (LQR)") and "MJX" not in n),
               key=lambda n: float(np.mean(runs[n][1]["mean_return"][-10:])))
    notes.append(f"latent analysis uses the run {best!r} (best final return)")
    state = runs[best][0]
    traj = _collect(learn_env, state, jax.random.key(7), sz["vae_episodes"], T)
    mask = np.asarray(traj.mask) > 0  # [T, E]
    obs, truth = np.asarray(traj.obs), np.asarray(traj.true_symbols)
    e0 = mask[:, 0]
    if e0.sum() < 10 or mask.sum() < 50:
        notes.append("latent analysis skipped: episodes too short")
    else:
        mean, std = (np.asarray(x) for x in jax.jit(
            lambda o: pc.perceive(state, o, return_std=True))(obs.reshape((-1, *obs.shape[2:]))))
        mean, std = mean.reshape((*mask.shape, 4)), std.reshape((*mask.shape, 4))
        align = pc.align_similarity(mean[:, 0][e0], truth[:, 0][e0])
        held = mask.copy()
        held[:, 0] = False
        if held.sum() < 20:
            held = mask
        names = ["x", "x_dot", "theta", "theta_dot"]
        latents = [("perceptor (aligned, 1 episode)", align(mean[held]), mean[held])]
        if pixels:  # the beta-VAE baseline encodes frames
            vae = pc.train_beta_vae(obs[mask], key=jax.random.key(3), config=pc.VAEConfig(
                beta=0.1, steps=sz["vae_steps"], conv_features=feat, hidden=sz["hidden"]))
            timings["beta_vae_fit"] = {"run_s": vae.seconds}
            z_all, zs_all = pc.vae_encode(vae, obs.reshape((-1, *obs.shape[2:])))
            z_all, zs_all = z_all.reshape((*mask.shape, 4)), zs_all.reshape((*mask.shape, 4))
            probe = pc.linear_probe(z_all[:, 0][e0], truth[:, 0][e0])
            probe_all = pc.linear_probe(z_all[held], truth[held])  # in-sample upper bound
            latents += [("beta-VAE (linear probe, 1 episode)", probe(z_all[held]), z_all[held]),
                        ("beta-VAE (linear probe, in-sample)", probe_all(z_all[held]),
                         z_all[held])]
        else:
            notes.append("state observations: the beta-VAE baseline of Fig. 26 (it encodes "
                         "frames) runs with observation=pixels")
        for method, pred, lat in latents:
            r2 = pc.r2_score(truth[held], pred)
            err = pc.mae(truth[held], pred)
            d = pc.dci(lat, truth[held])
            row = {"experiment": "latents", "method": method}
            row.update({f"R2_{n}": float(v) for n, v in zip(names, r2, strict=True)})
            row.update({f"MAE_{n}": float(v) for n, v in zip(names, err, strict=True)})
            row.update({"DCI_disentanglement": d["disentanglement"],
                        "DCI_completeness": d["completeness"]})
            table.append(row)
            k = "perceptor" if method.startswith("perceptor") else (
                "vae_insample" if "in-sample" in method else "vae")
            for n, v in zip(names, r2, strict=True):
                metrics[f"{k}_R2_{n}"] = float(v)
            metrics[f"{k}_DCI_D"] = d["disentanglement"]
        # Fig. 26: one held-out episode, mean +- 1 sigma vs truth.
        ep = 1 if mask.shape[1] > 1 else 0
        m_ep = mask[:, ep]
        t_ax = np.arange(int(m_ep.sum()))
        panels = [("perceptor (aligned)", align(mean[:, ep][m_ep]), align.std(std[:, ep][m_ep]))]
        if pixels:
            panels.append(("beta-VAE (linear probe, in-sample)", probe_all(z_all[:, ep][m_ep]),
                           probe_all.std(zs_all[:, ep][m_ep])))
        fig, axes = plt.subplots(4, len(panels), figsize=(5.5 * len(panels), 8), sharex=True,
                                 squeeze=False)
        for col, (title, mu, sd) in enumerate(panels):
            for i, n in enumerate(names):
                ax = axes[i, col]
                ax.plot(t_ax, truth[:, ep][m_ep][:, i], "k", lw=1, label="true")
                ax.plot(t_ax, mu[:, i], lw=2, label="predicted mean")
                ax.fill_between(t_ax, mu[:, i] - sd[:, i], mu[:, i] + sd[:, i], alpha=0.3)
                ax.set_ylabel(n)
                if i == 0:
                    ax.set_title(title)
                    ax.legend(fontsize=7)
        for ax in axes[-1]:
            ax.set_xlabel("time step")
        ctx.savefig(fig, "fig26_latents")

    notes.append(f"device: {jax.devices()[0].device_kind}; learning runs on the pure-JAX twin "
                 f"from {'pixels' if pixels else 'the true state'} "
                 f"({N} episodes x {T} steps per iteration)" + (
                     "; MJX run uses the host-callback LQR" if sz["mjx_iters"] else ""))
    notes.append(f"threshold = 195/200 of the horizon = {threshold:g}; env steps count "
                 "transitions actually taken (sum of episode lengths)")
    notes.append("eq. 50's program passes only sign(-K sigma) to the env, so the return constrains "
                 "the perceptor's mean along K alone (scaled by the noise): the individual "
                 "latents x, x_dot, theta, theta_dot are not identifiable from the reward, and "
                 "the alignment R^2 measures how far the learnt latents drift from the state; "
                 "the sign is also scale invariant, so the mean can grow without bound and a "
                 "too-large learning rate collapses the policy to one action")
    return {"metrics": metrics, "table": table, "timings": timings, "notes": notes}
