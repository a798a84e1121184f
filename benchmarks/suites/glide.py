"""GLIDE (thesis ch. 3, Fig. 18-20): symbol grounding from simulated eye-tracking demonstrations.

Full pipeline per demonstration: AprilTag calibration of the up-to-scale SLAM trajectory ->
ray casting of the gaze pixels -> fixation program -> segmentation against the plan ->
localisation of every cube -> instance learning on the ceiling image -> detection of every
cube in a new image. Segmenters compared on the same fixations: the thesis's prior-proposal
importance sampling (Alg. 1), the same importance sampler with the exact DP posterior as
proposal, the exact DP posterior (integer prior), our better-specified mixture model, ruptures
Dynp (known number of change points), a left-to-right Gaussian HMM (hmmlearn) and I-DT fixation
detection with dwell grouping. Segmentation runs on fixations ray-cast onto the mid-cube plane;
localisation and instance learning on the parallax-corrected fixations (`correct_parallax`:
each action's rays re-cast onto its item's surface).
"""

from __future__ import annotations

import time

import jax
import numpy as np

from benchmarks import Setting, register

SETTINGS = {
    "participants": Setting(2, 5, "simulated participants (eye height, dwell, anchoring drawn)"),
    "demos": Setting(2, 10, "demonstrations per participant in the main table"),
    "sweep_demos": Setting(2, 10, "demonstrations per point of the glance / noise / rate sweeps"),
    "samples": Setting(100_000, 100_000, "importance samples of the thesis's segmenter"),
    "dp_samples": Setting(10_000, 10_000, "importance samples with the exact DP as proposal"),
    "glances": Setting("0.3", "0,0.1,0.2,0.3", "look-ahead glance rates of the sweep"),
    "noises": Setting("6", "2,4,8", "tracker noise levels (pixels) of the sweep"),
}


def _floats(text: str, name: str) -> tuple[float, ...]:
    try:
        return tuple(float(v) for v in text.split(","))
    except ValueError:
        raise ValueError(f"benchmark suite 'glide': setting {name!r} expects a comma list of "
                         f"numbers, got {text!r}.") from None


D_MAX = 1.2  # the table diameter, as in the thesis


def _participant_config(rng, base):
    import dataclasses

    return dataclasses.replace(
        base, eye_height=float(rng.uniform(0.65, 0.85)),
        dwell_s=(float(rng.uniform(0.7, 0.9)), float(rng.uniform(1.2, 1.6))),
        anchor_offset=float(rng.uniform(0.5, 0.9)))


def _pipeline(demo, glide):
    """Tag calibration + ray casting: fixations [T, 2], kept indices, metric poses [N, 4, 4],
    calibration."""
    cal = glide.calibrate_from_tags(demo.calib_images, demo.intrinsics, dict(demo.tags),
                                    demo.calib_slam_poses)
    poses = glide.apply_similarity(cal, demo.slam_poses)
    f, kept = glide.fixations_from_gaze(demo.gaze_px, demo.intrinsics, poses,
                                        plane_height=demo.scene.cube_size / 2,
                                        table_radius=demo.scene.table_radius)
    return f, kept, poses, cal


def _corrected(glide, demo, kept, poses, seg):
    """Parallax-corrected fixations [T, 2] and their plane heights [T] for one segmentation."""
    return glide.correct_parallax(demo.gaze_px[kept], demo.intrinsics, poses[kept], seg,
                                  cube_size=demo.scene.cube_size,
                                  base_height=demo.scene.cube_size / 2)


def _true_cuts(labels, num_actions):
    return np.append(np.searchsorted(labels, np.arange(2 * num_actions - 1)), len(labels))


def _cuts_from_states(states, k, t):
    cuts = [0]
    for j in range(1, k):
        idx = np.nonzero(states >= j)[0]
        cuts.append(int(idx[0]) if idx.size else t)
    cuts.append(t)
    return np.maximum.accumulate(np.asarray(cuts))


def _ruptures(f, k):
    import ruptures as rpt

    bk = rpt.Dynp(model="l2", min_size=2, jump=5).fit(f).predict(n_bkps=k - 1)
    return np.asarray([0, *bk], np.int32)


def _hmm(f, k, seed):
    from hmmlearn import hmm

    t = len(f)
    model = hmm.GaussianHMM(n_components=k, covariance_type="diag", n_iter=20,
                            init_params="", params="mc", random_state=seed)
    trans = np.zeros((k, k))
    for j in range(k):
        stay = 1.0 - 1.0 / max(t / k, 2.0)
        trans[j, j] = stay if j < k - 1 else 1.0
        if j < k - 1:
            trans[j, j + 1] = 1.0 - stay
    model.startprob_ = np.eye(k)[0]
    model.transmat_ = trans
    edges = np.linspace(0, t, k + 1).astype(int)
    model.means_ = np.stack([f[a:max(b, a + 1)].mean(0) for a, b in zip(edges[:-1], edges[1:],
                                                                       strict=True)])
    model.covars_ = np.full((k, 2), 0.02 ** 2)
    model.fit(f)
    return _cuts_from_states(model.predict(f), k, t)


def _seg_from_cuts(glide, plans, cuts, method):
    return glide.Segmentation.from_cuts(plans[:1], np.asarray(cuts), method=method)


ROBUST = {"mixture (ours)"}  # our pipeline localises with median / MAD (glance-resistant)


def _cube_errors(glide, f, seg, demo, *, robust=False):
    loc = glide.localise(f, seg, robust=robust)
    # a cube whose action segments are all empty (possible for the peers) is not localised
    return [float(np.linalg.norm(loc[glide.cube_location(c)][0] - p))
            if glide.cube_location(c) in loc else float("inf")
            for c, p in demo.cube_positions.items()]


def _appearance_correct(glide, demo, f, heights, seg):
    project_np = glide.engine.project_np
    f3 = np.concatenate([f, np.asarray(heights, np.float64)[:, None]], 1)
    fpx = project_np(f3, demo.ceiling_intrinsics, demo.ceiling_pose)
    inst = glide.learn_instances(demo.ceiling_image, fpx, seg)
    found = inst.detect(demo.new_image)
    px_per_m = demo.scene.ceiling_focal / (demo.scene.ceiling_height - demo.scene.cube_size)
    ok = []
    for cube in demo.cube_positions:
        if cube not in found:
            ok.append(False)
            continue
        true = project_np(np.array([[*demo.new_positions[cube], demo.scene.cube_size / 2]]),
                          demo.ceiling_intrinsics, demo.ceiling_pose)[0]
        ok.append(bool(np.linalg.norm(found[cube][0] - true) < 0.5 * demo.scene.cube_size
                       * px_per_m))
    return ok, inst


SEGMENTERS = ("thesis IS", "IS, DP proposal", "exact DP", "mixture (ours)", "ruptures Dynp",
              "LR-HMM", "I-DT dwells")
MODEL_METHODS = (("thesis IS", "is"), ("IS, DP proposal", "is-dp"), ("exact DP", "dp"),
                 ("mixture (ours)", "mixture"))


first_call: dict[str, float] = {}  # wall time of each method's first call (compile + run)


def _time_cached(fn, *args, first, repeats=2):
    """Best-of-`repeats` run time of an already compiled call (the jit cache is hit, so no
    second compile); `compile_s` is the first call's wall time minus that run time."""
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t0)
    return {"compile_s": max(first - best, 0.0), "run_s": best}


def _segment_all(glide, f, demo, rates, key, samples, *, peers=True, mixture_cfg=None,
                 dp_samples=10_000, methods=MODEL_METHODS):
    out, times = {}, {}
    kw = dict(lambda_m=rates["lambda_m"], lambda_s=rates["lambda_s"], d_max=D_MAX)
    for name, method in methods:
        t0 = time.perf_counter()
        seg = glide.infer_segments(f, demo.plans, key=key, method=method, mixture=mixture_cfg,
                                   num_samples=dp_samples if method == "is-dp" else samples,
                                   **kw)
        jax.block_until_ready(seg.cuts)
        times[name] = time.perf_counter() - t0
        first_call.setdefault(name, times[name])
        out[name] = seg
    if peers:
        from benchmarks.suites._glide_baselines import dwell_segmentation

        k = 2 * len(demo.plan) - 1
        peer_fns = (("ruptures Dynp", lambda: _ruptures(f, k)),
                    ("LR-HMM", lambda: _hmm(f, k, 0)),
                    ("I-DT dwells", lambda: dwell_segmentation(
                        f, len(demo.plan), min_samples=int(round(0.1 * demo.config.rate_hz)))))
        if peers == "cheap":
            peer_fns = peer_fns[2:]
        for name, fn in peer_fns:
            t0 = time.perf_counter()
            cuts = fn()
            times[name] = time.perf_counter() - t0
            out[name] = _seg_from_cuts(glide, demo.plans, cuts, name)
    return out, times


def _plot_program(ctx, glide, demo, f, seg):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Ellipse, Rectangle

    colours = {c: np.asarray(v[::-1]) / 255.0 for c, v in demo.scene.colours}
    fig, ax = plt.subplots(figsize=(6.5, 6.5))
    ax.add_patch(Circle((0, 0), demo.scene.table_radius, color="#d8c3a5", alpha=0.5))
    labels = glide.labels_from_cuts(seg.cuts, len(f))
    ax.plot(f[:, 0], f[:, 1], "-", color="0.6", lw=0.4, zorder=1)
    for k, (step, a, b) in enumerate(seg.action_segments()):
        col = colours.get(step[1], "k") if step[0] == "pick" else "purple"
        ax.scatter(f[a:b, 0], f[a:b, 1], s=4, color=col, zorder=2)
        del k
    loc = glide.localise(f, seg, robust=True)
    for sym, (mu, cov) in loc.items():
        if sym.startswith("atop-") or sym not in {glide.cube_location(c) for c in colours} | {
                glide.BUILDING_AREA}:
            continue
        col = "purple" if sym == glide.BUILDING_AREA else colours[sym.removesuffix("-location")]
        sd = np.sqrt(np.diag(cov))
        ax.add_patch(Ellipse(mu, 2 * sd[0], 2 * sd[1], fill=False, ec="k", lw=1.5, zorder=3))
        ax.add_patch(Ellipse(mu, 4 * sd[0], 4 * sd[1], fill=False, ec=col, lw=1.5, zorder=3))
    hc = demo.scene.cube_size
    for c, p in demo.cube_positions.items():
        ax.add_patch(Rectangle(p - hc / 2, hc, hc, fill=False, ec=colours[c], lw=2, ls="--"))
    ba = demo.item_positions[glide.BUILDING_AREA]
    ax.add_patch(Rectangle(ba - hc / 2, hc, hc, fill=False, ec="purple", lw=2, ls="--"))
    trans = labels % 2 == 1
    ax.scatter(f[trans, 0], f[trans, 1], s=3, color="0.4", marker="x", zorder=2)
    ax.set_aspect("equal")
    ax.set_xlim(-0.62, 0.62)
    ax.set_ylim(-0.62, 0.62)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title("Fixation program and inferred item locations (mixture model, parallax-"
                 "corrected, median/MAD)\nellipses: 1 sd (black), 2 sd (colour); dashed: true "
                 "cubes; x: transitions", fontsize=9)
    ctx.savefig(fig, "fixation_program")


def _plot_hist(ctx, errors):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    bins = np.linspace(0, 0.4, 21)
    for name in ("thesis IS", "IS, DP proposal", "exact DP", "mixture (ours)"):
        e = np.clip(np.asarray(errors[name]), 0, 0.399)
        w = np.ones_like(e) / max(len(e), 1)
        ax.hist(e, bins=bins, weights=w, histtype="step", lw=2,
                label=f"{name}: {np.mean(np.asarray(errors[name]) < 0.1):.0%} < 10 cm")
    ax.axvline(0.1, color="k", ls="--", lw=1)
    ax.set_xlabel("cube localisation error (m), clipped at 0.4")
    ax.set_ylabel("probability mass")
    ax.set_title("Localisation error over all cubes and demonstrations (cf. thesis Fig. 19: 73%)",
                 fontsize=9)
    ax.legend(fontsize=8)
    ctx.savefig(fig, "localisation_error")


def _plot_instances(ctx, inst):
    import cv2
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    syms = list(inst.models)
    n_crops = 6
    fig, axes = plt.subplots(len(syms), n_crops + 1, figsize=(1.3 * (n_crops + 1),
                                                              1.3 * len(syms)))
    axes = np.atleast_2d(axes)
    for i, s in enumerate(syms):
        m = inst.models[s]
        idx = np.linspace(0, len(m.crops) - 1, n_crops).round().astype(int)
        for j, c in enumerate(idx):
            axes[i, j].imshow(cv2.cvtColor(m.crops[c], cv2.COLOR_BGR2RGB))
            axes[i, j].axis("off")
        axes[i, -1].imshow(cv2.cvtColor(m.mean_image, cv2.COLOR_BGR2RGB))
        axes[i, -1].axis("off")
        axes[i, 0].set_title(s, fontsize=8, loc="left")
    axes[0, -1].set_title("mean", fontsize=8)
    fig.suptitle("Crops at grounded fixations (Fig. 20a) and learnt mean appearance (Fig. 20b)",
                 fontsize=9)
    ctx.savefig(fig, "instances")


SWEEP_METHODS = (("thesis IS", "is"), ("exact DP", "dp"), ("mixture (ours)", "mixture"))


def _sweep_point(glide, key, base_cfg, n, rates, samples, methods=SWEEP_METHODS):
    res = {m: [] for m in (*(name for name, _ in methods), "I-DT dwells")}
    for i in range(n):
        demo = glide.simulate(jax.random.fold_in(key, i), config=base_cfg, render=True)
        f, kept, poses, _ = _pipeline(demo, glide)
        segs, _ = _segment_all(glide, f, demo, rates, jax.random.fold_in(key, 10_000 + i),
                               samples, peers="cheap", methods=methods)
        for m, s in segs.items():
            res[m] += _cube_errors(glide, _corrected(glide, demo, kept, poses, s)[0], s, demo,
                                   robust=m in ROBUST)
    return {m: float(np.mean(np.asarray(v) < 0.1)) for m, v in res.items()}


@register("glide", cost=54,
          description="GLIDE symbol grounding from simulated eye tracking: thesis IS vs "
          "exact DP vs mixture model vs ruptures / HMM / I-DT", thesis="ch. 3, Fig. 18-20",
          settings=SETTINGS)
def run(ctx):
    from jaxabs import glide

    size = ctx.settings
    first_call.clear()
    key = jax.random.key(2026)
    rng = np.random.default_rng(5)
    base = glide.DemoConfig()
    errors = {m: [] for m in SEGMENTERS}
    errors_flat = {m: [] for m in SEGMENTERS}  # without parallax correction
    bound = {m: [] for m in SEGMENTERS}
    times = {m: [] for m in SEGMENTERS}
    appearance = {"thesis IS": [], "mixture (ours)": []}
    ess = {"thesis IS": [], "IS, DP proposal": []}
    pose_err, tvals, stats = [], [], []
    first = None
    for p in range(size["participants"]):
        cfg = _participant_config(rng, base)
        demos = [glide.simulate(jax.random.fold_in(key, 100 * p + d), config=cfg)
                 for d in range(size["demos"])]
        # rates from one labelled demonstration per participant (thesis 3.5.1)
        f0, kept0, _, _ = _pipeline(demos[0], glide)
        rates = glide.fit_rates(f0, demos[0].labels[kept0], d_max=D_MAX)
        stats.append((rates["mean_step_action"], rates["mean_step_transition"]))
        for d, demo in enumerate(demos):
            t0 = time.perf_counter()
            f, kept, poses, cal = _pipeline(demo, glide)
            t_pipe = time.perf_counter() - t0
            pose_err.append(float(np.median(np.linalg.norm(
                glide.apply_similarity(cal, demo.slam_poses)[:, :3, 3]
                - demo.camera_to_world[:, :3, 3], axis=1))))
            tvals.append(len(f))
            truth = _true_cuts(demo.labels[kept], len(demo.plan))
            segs, tm = _segment_all(glide, f, demo, rates, jax.random.fold_in(key, 7 * p + d),
                                    size["samples"], dp_samples=size["dp_samples"])
            corrected = {}
            for m, s in segs.items():
                corrected[m] = _corrected(glide, demo, kept, poses, s)
                errors[m] += _cube_errors(glide, corrected[m][0], s, demo, robust=m in ROBUST)
                errors_flat[m] += _cube_errors(glide, f, s, demo, robust=m in ROBUST)
                bound[m].append(float(np.mean(np.abs(np.asarray(s.cuts) - truth))))
                times[m].append(tm[m] + t_pipe)
            for m in ess:
                ess[m].append(float(segs[m].ess))
            for m in appearance:
                ok, inst = _appearance_correct(glide, demo, *corrected[m], segs[m])
                appearance[m] += ok
                if first is None and m == "mixture (ours)":
                    first = (demo, f, corrected[m][0], segs[m], inst)
            ctx.log(f"participant {p} demo {d}: T={len(f)}, within 10 cm: " + ", ".join(
                f"{m} {np.mean(np.asarray(errors[m][-5:]) < 0.1):.0%}" for m in SEGMENTERS))

    table = []
    n_samp = {"thesis IS": size["samples"], "IS, DP proposal": size["dp_samples"]}
    for m in SEGMENTERS:
        e = np.asarray(errors[m])
        row = {"segmenter": m, "cubes<10cm": float(np.mean(e < 0.1)),
               "median_err_cm": float(100 * np.median(e)),
               "median_err_no_parallax_corr_cm": float(100 * np.median(errors_flat[m])),
               "boundary_err_fix": float(np.mean(bound[m])),
               "s_per_demo": float(np.median(times[m]))}
        if m in appearance:
            row["appearance_ok"] = float(np.mean(appearance[m]))
        if m in ess:
            row["samples"] = n_samp[m]
            row["ESS"] = float(np.median(ess[m]))
        table.append(row)

    # sweeps: look-ahead glances, tracker noise, sampling rate
    import dataclasses
    sweep_rates = rates
    sweeps = []
    n_sw = size["sweep_demos"]
    glances = _floats(size["glances"], "glances")
    noises = _floats(size["noises"], "noises")
    # quick: the thesis model's exact DP is left out of the sweeps (it is in the main table)
    sweep_methods = SWEEP_METHODS[::2] if ctx.quick else SWEEP_METHODS
    for g in glances:
        r = _sweep_point(glide, jax.random.fold_in(key, 50_000 + int(100 * g)),
                         dataclasses.replace(base, glance_rate=g), n_sw, sweep_rates,
                         size["samples"], sweep_methods)
        sweeps.append({"sweep": f"glances {g:.0%}", **{f"{m} <10cm": v for m, v in r.items()}})
        ctx.log(f"sweep glances {g}: {r}")
    for nz in noises:
        r = _sweep_point(glide, jax.random.fold_in(key, 60_000 + int(nz)),
                         dataclasses.replace(base, noise_px=nz, outlier_rate=0.02), n_sw,
                         sweep_rates, size["samples"], sweep_methods)
        sweeps.append({"sweep": f"noise {nz:g}px, 2% jumps", **{f"{m} <10cm": v
                                                               for m, v in r.items()}})
        ctx.log(f"sweep noise {nz}: {r}")
    r = _sweep_point(glide, jax.random.fold_in(key, 70_000), dataclasses.replace(
        base, rate_hz=30.0), n_sw, sweep_rates, size["samples"], sweep_methods)
    sweeps.append({"sweep": "30 Hz", **{f"{m} <10cm": v for m, v in r.items()}})
    ctx.log(f"sweep 30 Hz: {r}")

    # timing: IS samples/s (one vmapped call), DP and mixture, compile separately
    demo, f, f_corr, seg, inst = first
    problem = glide.engine.prepare(f, demo.plans, lambda_m=rates["lambda_m"],
                                   lambda_s=rates["lambda_s"], d_max=D_MAX)
    n_pad = problem.prefix.shape[0] - 1
    S = size["samples"]

    def is_call(k, prob):
        return glide.engine.segment_alg1(k, prob, num_samples=S)

    t_is = _time_cached(is_call, jax.random.key(0), problem, first=first_call["thesis IS"])
    t_dp = _time_cached(glide.engine.segment_dp, problem, first=first_call["exact DP"])
    S_dp = size["dp_samples"]

    def is_dp_call(k, prob):
        return glide.engine.segment_is_dp(k, prob, num_samples=S_dp)

    t_isdp = _time_cached(is_dp_call, jax.random.key(0), problem,
                          first=first_call["IS, DP proposal"])
    timings = {"device": jax.devices()[0].device_kind, "T": len(f), "T_padded": n_pad,
               "is_samples": S, "is_compile_s": t_is["compile_s"], "is_run_s": t_is["run_s"],
               "is_samples_per_s": S / t_is["run_s"], "dp_compile_s": t_dp["compile_s"],
               "dp_run_s": t_dp["run_s"], "is_dp_samples": S_dp,
               "is_dp_compile_s": t_isdp["compile_s"], "is_dp_run_s": t_isdp["run_s"],
               "is_dp_samples_per_s": S_dp / t_isdp["run_s"]}
    if not ctx.quick:
        # memory/time at T = 5000, 20 actions (K = 39): tables are rebuilt per segment
        big = np.cumsum(np.random.default_rng(0).normal(0, 0.01, (5000, 2)), axis=0)
        plan20 = [tuple(("pick", f"c{i}", f"c{i}-location") for i in range(20))]
        big_problem = glide.engine.prepare(big, plan20, lambda_m=90.0, lambda_s=0.9,
                                           d_max=D_MAX, bucket=5000)
        t0 = time.perf_counter()
        jax.block_until_ready(glide.engine.segment_dp(big_problem).cuts)
        first_big = time.perf_counter() - t0
        t_big = _time_cached(glide.engine.segment_dp, big_problem, first=first_big, repeats=1)
        timings.update(dp_T5000_L20_compile_s=t_big["compile_s"], dp_T5000_L20_run_s=t_big["run_s"])

    _plot_program(ctx, glide, demo, f_corr, seg)
    _plot_hist(ctx, errors)
    _plot_instances(ctx, inst)
    from benchmarks.suites._glide_recordings import run_recordings

    recordings = run_recordings(ctx, glide)  # issue 29: from rendered tracker exports

    rows = {r["segmenter"]: r for r in table}
    metrics = {
        "cubes_within_10cm_mixture": rows["mixture (ours)"]["cubes<10cm"],
        "cubes_within_10cm_thesis_is": rows["thesis IS"]["cubes<10cm"],
        "cubes_within_10cm_is_dp_proposal": rows["IS, DP proposal"]["cubes<10cm"],
        "cubes_within_10cm_exact_dp": rows["exact DP"]["cubes<10cm"],
        "median_err_cm_mixture": rows["mixture (ours)"]["median_err_cm"],
        "median_err_cm_mixture_no_parallax_corr":
            rows["mixture (ours)"]["median_err_no_parallax_corr_cm"],
        "appearance_correct_mixture": rows["mixture (ours)"]["appearance_ok"],
        "appearance_correct_thesis_is": rows["thesis IS"]["appearance_ok"],
        "is_ess_median": float(np.median(ess["thesis IS"])),
        "is_dp_ess_median": float(np.median(ess["IS, DP proposal"])),
        "is_dp_ess_fraction_median": float(np.median(ess["IS, DP proposal"])) / S_dp,
        "is_samples_per_s": timings["is_samples_per_s"],
        "median_head_position_error_m": float(np.median(pose_err)),
        "mean_T": float(np.mean(tvals)),
        "sim_mean_step_action_cm": float(100 * np.mean([s[0] for s in stats])),
        "sim_mean_step_transition_cm": float(100 * np.mean([s[1] for s in stats])),
        **recordings["metrics"],
    }
    notes = [
        f"{size['participants']} participants x {size['demos']} demos, 5 cubes each; thesis: 73% "
        "of cubes < 10 cm, 71% appearances correct (human data).",
        "appearance correct = the detector, trained on the demo's ceiling image, finds the cube "
        "within half a cube side of its true position in a new image with rearranged cubes.",
        "boundary_err_fix = mean |inferred cut - true cut| in fixations; s_per_demo includes "
        "calibration + ray casting and, for the first demos, compilation.",
        f"IS with the prior as proposal collapses: median ESS {np.median(ess['thesis IS']):.2f} "
        f"of {size['samples']} samples; with the DP posterior as proposal (same model, same "
        f"jaxabs.infer.Importance engine): {np.median(ess['IS, DP proposal']):.0f} of {S_dp}.",
        "median_err_cm uses parallax-corrected fixations (each action's rays re-cast onto its "
        "item's surface); median_err_no_parallax_corr_cm localises on the mid-cube plane.",
        "localisation: the thesis's diagonal Gaussian (mean) for every row but 'mixture (ours)', "
        "which uses its median / MAD (glances inside a correctly segmented action otherwise pull "
        "the mean by up to ~13 cm).",
        "ruptures Dynp uses jump=5 (boundaries on a 5-sample grid) to keep it tractable.",
        "sweeps (cubes < 10 cm): " + "; ".join(
            f"{s['sweep']}: " + ", ".join(f"{k.removesuffix(' <10cm')} {v:.0%}"
                                          for k, v in s.items() if k != 'sweep')
            for s in sweeps),
        *recordings["notes"],
    ]
    return {"metrics": metrics, "table": table,
            "tables": {"sweeps: cubes within 10 cm": sweeps,
                       "recordings: end to end per format": recordings["rows"],
                       "recordings: fixation onsets vs truth": recordings["fixation_rows"]},
            "timings": timings, "notes": notes}
