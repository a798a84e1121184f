"""Suite `infer`: importance sampling on the thesis's Appendix A models and the GLIDE sampler.

Side by side in one process, on one device:
- `jaxabs.infer.Importance` (one jitted vmapped draw + weight call);
- a hand-rolled `numpyro.infer.Predictive` + `log_likelihood` loop (what users
  write today), with NumPyro's defaults (eager) and with `parallel=True` under jit;
- NumPyro NUTS on the coin models.

Reported: samples/s, effective samples/s (Kish ESS of the weights for importance
sampling; `numpyro.diagnostics.effective_sample_size` of theta for NUTS), the
estimate of p(theta > 0.7 | y) against the exact Beta answers, the posterior
over the curve-fitting degree m against the exact one, and the GLIDE
segmentation model (thesis sec. 3.4.3, Alg. 1 steps 1-3) throughput.
"""

from __future__ import annotations

import time

import numpy as np

from benchmarks import Setting, register

EXACT_SINGLE = 0.44823  # 1 - BetaCDF(0.7 | 6, 3)
EXACT_MANY = 0.21030  # 1 - BetaCDF(0.7 | 7, 5)


def _time_eager(fn, *args, repeats: int = 1):
    """(output, {"compile_s": first call incl. tracing, "run_s": best later call})."""
    import jax

    t0 = time.perf_counter()
    out = jax.block_until_ready(fn(*args))
    first = time.perf_counter() - t0
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t0)
    return out, {"compile_s": max(first - best, 0.0), "run_s": best, "runs": repeats + 1}


def _handrolled(model, num_samples: int, *, parallel: bool):
    """The usual user code: prior draws with Predictive, weights with log_likelihood."""
    import jax
    import jax.numpy as jnp
    from numpyro.infer import Predictive, log_likelihood

    pred = Predictive(model, num_samples=num_samples, return_sites=["theta"], parallel=parallel)

    def fn(key, y):
        samples = pred(key, y)
        ll = log_likelihood(model, samples, y, parallel=parallel)
        log_w = sum(v.reshape(num_samples, -1).sum(axis=1) for v in ll.values())
        p = jax.nn.softmax(log_w)
        return p @ (samples["theta"] > 0.7).astype(p.dtype), 1.0 / jnp.sum(p**2)

    return fn


def _nuts(model, y, *, key, num_warmup: int, num_samples: int):
    import jax
    import numpy as onp
    from numpyro.diagnostics import effective_sample_size
    from numpyro.infer import MCMC, NUTS

    mcmc = MCMC(NUTS(model), num_warmup=num_warmup, num_samples=num_samples,
                progress_bar=False)
    k1, k2 = jax.random.split(key)
    t0 = time.perf_counter()
    mcmc.run(k1, y)
    jax.block_until_ready(mcmc.get_samples())
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    mcmc.run(k2, y)  # compiled: warm-up + sampling only
    theta = jax.block_until_ready(mcmc.get_samples()["theta"])
    run_s = time.perf_counter() - t0
    ess = float(effective_sample_size(onp.asarray(theta)[None]))
    est = float(onp.mean(onp.asarray(theta) > 0.7))
    # MCMC standard error of the indicator mean from the ESS of theta (approximate).
    se = float(np.sqrt(est * (1 - est) / max(ess, 1.0)))
    return est, se, ess, {"compile_s": max(first - run_s, 0.0), "run_s": run_s}


# -- the GLIDE segmentation model (sec. 3.4.3, eqs. 10-15) -------------------------------------


def _glide_data(rng: np.random.Generator, *, num_actions: int = 5):
    """Synthetic fixation program: clusters on 5 items, long jumps between them (cm)."""
    angles = rng.uniform(0, 2 * np.pi, num_actions)
    radii = rng.uniform(10, 40, num_actions)
    items = np.stack([radii * np.cos(angles), radii * np.sin(angles)], axis=1)
    fix, ends, t = [], [], 0
    for k in range(num_actions):
        n = int(rng.integers(10, 20))
        steps = rng.exponential(0.81, n) * np.exp(1j * rng.uniform(0, 2 * np.pi, n))
        walk = items[k] + np.stack([np.cumsum(steps.real), np.cumsum(steps.imag)], 1) * 0.3
        fix.append(walk)
        t += n
        ends.append(t)
        if k + 1 < num_actions:  # a transition: 2-3 fixations spread along the way
            m = int(rng.integers(2, 4))
            a = np.linspace(0.2, 0.8, m)[:, None]
            fix.append(items[k] * (1 - a) + items[k + 1] * a + rng.normal(0, 2.0, (m, 2)))
            t += m
            ends.append(t)
    return np.concatenate(fix).astype(np.float32), np.asarray(ends)


def _glide_model_factory(plan_lengths, *, lambda_m: float, lambda_s: float, d_max: float):
    """A NumPyro model of GLIDE's fixation-program segmentation (Alg. 1 steps 1-3).

    plan ~ UniformCategorical(plans); L = len(plan); segment fractions
    ~ Dir(2L * 1_{2L-1}) (from K = 2 L_max - 1 Gamma draws, masked: the unused
    ones are auxiliary and cancel); the fixation likelihood is eq. 13-15 with
    rates lambda_m, lambda_s (1 / mean distance). Returns the segment ends [K].
    """
    import jax.numpy as jnp
    import numpyro
    import numpyro.distributions as dist

    lengths = jnp.asarray(plan_lengths, jnp.int32)
    k_max = 2 * int(max(plan_lengths)) - 1

    def model(fixations):
        t = fixations.shape[0]
        plan = numpyro.sample("plan", dist.Categorical(logits=jnp.zeros(lengths.shape[0])))
        n_seg = 2 * lengths[plan] - 1
        alpha = 2.0 * lengths[plan].astype(jnp.float32)
        g = numpyro.sample("g", dist.Gamma(alpha, 1.0).expand([k_max]).to_event(1))
        used = jnp.arange(k_max) < n_seg
        frac = jnp.where(used, g, 0.0)
        frac = frac / jnp.sum(frac)
        ends = jnp.round(jnp.cumsum(frac) * t).astype(jnp.int32)  # [K]
        seg = jnp.searchsorted(ends, jnp.arange(t), side="right")  # [T] segment of each fixation
        d = jnp.linalg.norm(fixations[1:] - fixations[:-1], axis=-1)  # [T-1]
        same = seg[1:] == seg[:-1]
        action = (seg[:-1] % 2) == 0
        ll_item = jnp.log(lambda_m) - lambda_m * d
        ll_trans = jnp.log(lambda_s) - lambda_s * jnp.maximum(d_max - d, 0.0)
        ll = jnp.where(same, jnp.where(action, ll_item, ll_trans), 0.0)
        numpyro.factor("fixations", jnp.sum(ll))
        return ends

    return model


# -- the suite ----------------------------------------------------------------------------------


@register("infer", cost=32,
          description="Importance sampling for NumPyro models (Appendix A, GLIDE) vs "
          "hand-rolled Predictive+log_likelihood and NUTS", thesis="App. A.3, Fig. 45; sec. 3.4.3",
          settings={"nuts_samples": Setting(2_000, 20_000, "NUTS draws (after 500 warm-up)"),
                    "curve_samples": Setting(100_000, 1_000_000,
                                             "importance samples, curve fitting")})
def run(ctx):
    import jax
    import jax.numpy as jnp
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from jaxabs import infer

    quick = ctx.quick
    on_accel = jax.default_backend() != "cpu"
    # Coin models: 10^5 samples on CPU in quick mode (the accuracy target); more on an
    # accelerator, which 10^5 samples do not fill.
    if quick:
        n_coin = 1_000_000 if on_accel else 100_000
    else:
        n_coin = 10_000_000 if on_accel else 1_000_000
    hand_n = 20_000 if quick else 100_000  # the sequential (default) hand-rolled loop
    n_curve = ctx.settings["curve_samples"]
    n_guided = 20_000 if quick else 200_000
    n_glide = 20_000 if quick else 200_000
    nuts_samples = ctx.settings["nuts_samples"]
    key = jax.random.key(0)
    table, timings, notes, metrics = [], {}, [], {}

    def row(model, method, n, t, ess, est=None, se=None, exact=None, **extra):
        r = {"model": model, "method": method, "samples": n,
             "compile_s": t["compile_s"], "run_s": t["run_s"],
             "samples_per_s": n / t["run_s"], "ess": float(ess),
             "ess_per_s": float(ess) / t["run_s"]}
        if est is not None:
            r["estimate"] = float(est)
            r["stderr"] = float(se)
            r["err_in_se"] = abs(float(est) - exact) / max(float(se), 1e-12)
        r.update(extra)
        table.append(r)
        timings[f"{model}/{method}"] = t
        return r

    # ---- coin models (A.3.2, A.3.3) ----
    coin_cases = [("single-flip", infer.coin_flip_model, jnp.asarray(1.0), EXACT_SINGLE),
                  ("many-flips", infer.many_flips_model, jnp.array([1.0, 0.0, 0.0, 1.0]),
                   EXACT_MANY)]
    for name, model, y, exact in coin_cases:
        ctx.log(f"{name}: Importance, {n_coin} samples")
        k_is, k_h, k_nuts, key = jax.random.split(key, 4)
        imp = infer.Importance(model, num_samples=n_coin)
        res, t = ctx.time_jitted(imp.draw, k_is, y)
        est, se = res.expectation(lambda z, ret: ret, with_stderr=True)
        r = row(name, "jaxabs Importance", n_coin, t, res.ess, est, se, exact,
                log_evidence=float(res.log_evidence),
                log_evidence_se=float(res.log_evidence_stderr))
        metrics[f"{name}_estimate"] = float(est)
        metrics[f"{name}_err_in_se"] = r["err_in_se"]
        ours_rate = r["samples_per_s"]

        ctx.log(f"{name}: hand-rolled Predictive + log_likelihood")
        (h_est, h_ess), t = _time_eager(_handrolled(model, hand_n, parallel=False), k_h, y)
        h = row(name, "Predictive+log_likelihood (defaults, eager)", hand_n, t, h_ess,
                h_est, np.sqrt(exact * (1 - exact) / h_ess), exact)
        (h_est, h_ess), t = ctx.time_jitted(_handrolled(model, n_coin, parallel=True), k_h, y)
        hj = row(name, "Predictive+log_likelihood (parallel, jit)", n_coin, t, h_ess,
                 h_est, np.sqrt(exact * (1 - exact) / h_ess), exact)
        metrics[f"{name}_speedup_vs_handrolled_default"] = ours_rate / h["samples_per_s"]
        metrics[f"{name}_speedup_vs_handrolled_jit"] = ours_rate / hj["samples_per_s"]

        ctx.log(f"{name}: NUTS")
        n_est, n_se, n_ess, t = _nuts(model, y, key=k_nuts, num_warmup=500,
                                      num_samples=nuts_samples)
        row(name, "NumPyro NUTS (500 warm-up)", nuts_samples, t, n_ess, n_est, n_se, exact)
    notes.append("Hand-rolled rows: the 'stderr' is the binomial se with the weights' ESS. "
                 "NUTS run_s includes its 500 warm-up steps (compiled, second run); its ESS "
                 "is the autocorrelation ESS of theta, the importance rows' ESS is Kish's "
                 "1 / sum p_i^2.")

    # ---- curve fitting with model selection (A.3.4) ----
    data_key = jax.random.key(8)
    xs, ys = infer.curve_fitting_data(data_key)
    log_post, log_z = infer.curve_fitting_exact(xs, ys)
    exact_post = np.exp(log_post)
    d = infer.MAX_DEGREE + 1
    one_hot = lambda z, ret: jax.nn.one_hot(z["m"], d)
    posts = {}

    ctx.log(f"curve: prior proposal, {n_curve} samples")
    k1, k2, k3, k4, key = jax.random.split(key, 5)
    imp = infer.Importance(infer.curve_fitting_model, num_samples=n_curve, batch_size=25_000)
    res_prior, t = ctx.time_jitted(imp.draw, k1, xs, ys)
    posts["IS, prior proposal (thesis)"] = np.asarray(res_prior.expectation(one_hot))
    row("curve-fitting", "jaxabs Importance, prior proposal", n_curve, t, res_prior.ess,
        log_evidence=float(res_prior.log_evidence),
        log_evidence_se=float(res_prior.log_evidence_stderr),
        p_m3=float(posts["IS, prior proposal (thesis)"][3]),
        mode_m=int(np.argmax(posts["IS, prior proposal (thesis)"])))

    ctx.log(f"curve: guided, {n_guided} samples")
    guide = infer.curve_fitting_guide(xs, ys)
    imp_g = infer.Importance(infer.curve_fitting_model, guide, num_samples=n_guided,
                             batch_size=min(n_guided, 20_000))
    res_g, t = ctx.time_jitted(imp_g.draw, k2, xs, ys)
    post_g, post_g_se = res_g.expectation(one_hot, with_stderr=True)
    posts["IS, Gaussian guide"] = np.asarray(post_g)
    row("curve-fitting", "jaxabs Importance, Gaussian guide", n_guided, t, res_g.ess,
        log_evidence=float(res_g.log_evidence), log_evidence_se=float(res_g.log_evidence_stderr),
        p_m3=float(post_g[3]), mode_m=int(np.argmax(post_g)))

    ctx.log("curve: enumerated m (vectorized), guided")
    t0 = time.perf_counter()
    enum = infer.enumerate_site(k3, infer.curve_fitting_model, "m", np.arange(d), xs, ys,
                                guide=guide, num_samples=n_guided // d, vectorized=True)
    jax.block_until_ready(enum.log_probs)
    t_enum = time.perf_counter() - t0
    posts["enumerated m, guided"] = np.exp(np.asarray(enum.log_probs))
    row("curve-fitting", "jaxabs enumerate_site(m), guided (incl. compile)",
        (n_guided // d) * d, {"compile_s": 0.0, "run_s": t_enum},
        float(sum(float(r.ess) for r in enum.results)),
        log_evidence=float(enum.log_evidence), log_evidence_se=float(enum.log_evidence_stderr),
        p_m3=float(posts["enumerated m, guided"][3]),
        mode_m=int(np.argmax(posts["enumerated m, guided"])))
    metrics.update({
        "curve_exact_log_evidence": float(log_z),
        "curve_exact_p_m3": float(exact_post[3]),
        "curve_exact_mode": int(np.argmax(exact_post)),
        "curve_guided_p_m3": float(post_g[3]),
        "curve_guided_mode": int(np.argmax(post_g)),
        "curve_guided_max_abs_err_p_m": float(np.max(np.abs(post_g - exact_post))),
        "curve_prior_ess": float(res_prior.ess),
    })
    # Robustness of "the mode is m = 3" to the data draw (exact, cheap).
    modes = {}
    for sd in (4.0, 2.0):
        ms = []
        for s in range(40):
            xs_s, ys_s = infer.curve_fitting_data(jax.random.key(s), noise_std=sd)
            ms.append(int(np.argmax(infer.curve_fitting_exact(xs_s, ys_s)[0])))
        modes[sd] = np.bincount(ms, minlength=d)
        metrics[f"curve_exact_mode3_fraction_sd{sd:g}"] = float(modes[sd][3] / 40)
    notes.append("Curve fitting: data key 8 with noise std 4 (the thesis's `(normal 0 4)`); "
                 "for the model as stated (likelihood std 1) the exact posterior mode is m=3 "
                 f"for {modes[4.0][3]}/40 data keys at noise std 4 and {modes[2.0][3]}/40 at "
                 "std 2. Key 8 is the first key (0, 1, ...) whose exact mode is 3. The prior "
                 "proposal's ESS is ~1: its posterior over m is one sample.")

    # plot: posterior over m, fitted curve, mode robustness
    fig, axes = plt.subplots(1, 3, figsize=(16, 4.3))
    ax = axes[0]
    width = 0.2
    floor = 1e-8
    ax.bar(np.arange(d) - 1.5 * width, np.maximum(exact_post, floor), width, label="exact",
           color="k")
    for i, (lab, p) in enumerate(posts.items()):
        ax.bar(np.arange(d) + (i - 0.5) * width, np.maximum(p, floor), width, label=lab)
    ax.set_yscale("log")
    ax.set_ylim(floor, 2.0)
    ax.set_xlabel("degree m")
    ax.set_ylabel("p(m | D) (log scale, floor 1e-8)")
    ax.set_xticks(np.arange(d))
    ax.set_title("posterior over the degree (A.3.4)")
    ax.legend(fontsize=8)
    ax = axes[1]
    samples, curves = res_g.resample(k4, 100)
    grid = jnp.linspace(-10.0, 10.0, 200)
    feats = jnp.vander(grid, d, increasing=True)
    used = jnp.arange(d)[None, :] <= samples["m"][:, None]
    grid_curves = jnp.where(used, samples["w"], 0.0) @ feats.T  # [100, 200]
    for c in np.asarray(grid_curves):
        ax.plot(grid, c, color="tab:blue", alpha=0.15, lw=1)
    post_mean = res_g.expectation(
        lambda z, ret: jnp.where(jnp.arange(d) <= z["m"], z["w"], 0.0)) @ feats.T
    ax.plot(grid, infer.curve_fitting_true_curve(grid), color="tab:green", lw=2,
            label="0.01 f(x)")
    ax.plot(grid, post_mean, color="tab:red", lw=2, label="posterior mean")
    ax.scatter(xs, ys, color="k", s=10, label="data", zorder=3)
    ax.set_title("fitted curve (cf. Fig. 45): 100 posterior draws")
    ax.legend(fontsize=8)
    ax = axes[2]
    ax.bar(np.arange(d) - 0.2, modes[4.0] / 40, 0.4, label="noise std 4 (thesis code)")
    ax.bar(np.arange(d) + 0.2, modes[2.0] / 40, 0.4, label="noise std 2")
    ax.set_xticks(np.arange(d))
    ax.set_xlabel("exact posterior mode of m")
    ax.set_ylabel("fraction of 40 data draws")
    ax.set_title("how often the exact mode is m (40 data keys)")
    ax.legend(fontsize=8)
    ctx.savefig(fig, "curve_fitting")

    # ---- GLIDE segmentation model (sec. 3.4.3) ----
    ctx.log(f"glide: {n_glide} samples")
    fix, true_ends = _glide_data(np.random.default_rng(0))
    glide_model = _glide_model_factory([4, 5, 6], lambda_m=1 / 0.81, lambda_s=1 / 6.29,
                                       d_max=float(np.max(np.linalg.norm(
                                           fix[1:] - fix[:-1], axis=-1))))
    imp = infer.Importance(glide_model, num_samples=n_glide, batch_size=min(n_glide, 20_000))
    res, t = ctx.time_jitted(imp.draw, key, jnp.asarray(fix))
    ends_hat = np.asarray(res.expectation(lambda z, ret: ret.astype(jnp.float32)))
    err = float(np.mean(np.abs(ends_hat[: len(true_ends)] - true_ends)))
    row("glide-segmentation", "jaxabs Importance, prior proposal", n_glide, t, res.ess,
        boundary_mae=err)
    metrics["glide_ess"] = float(res.ess)
    metrics["glide_boundary_mae_fixations"] = err
    notes.append(f"GLIDE: synthetic program of T={fix.shape[0]} fixations, 5 actions (9 "
                 "segments), plans of length 4/5/6; boundary_mae = mean |weighted-average "
                 "boundary - true| in fixations (Alg. 1 line 24). The prior proposal's ESS "
                 "on this sharp likelihood is ~1, as for curve fitting: this row measures "
                 "throughput of the model, not a good proposal.")
    return {"metrics": metrics, "table": table, "timings": timings, "notes": notes}
