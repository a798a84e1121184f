"""Suite `pimachine-dqn`: the pi-machine explains a deep Q-network playing Pong (Fig. 42).

1. The DQN: a small CNN Q-network trained from 32x32 pixel frames on our pure-JAX Pong
   (`jaxabs.perceptor.envs.pong`, the experiment in `benchmarks.pong`) by
   `python -m benchmarks.pong.train_dqn`; its float16 parameters (~0.5 MB) and learning curve
   are committed under `benchmarks/pong/pretrained/`, so the suite loads them (no training in
   the suite).
2. One game of the DQN is recorded; the detectors read the paddles and the ball from every
   frame (their error against the true state is reported); the actions are `move(theta)`
   with NOOP / RIGHT / LEFT = `move(0)` / `move(1)` / `move(-1)`.
3. `pm.induce` explains the single game in the thesis's context "the ball is approaching"
   (`A = {move(theta)}`, `sigma_act = L2`, `sigma_len = 0`, f = C + L as eq. 56), over the
   motion detectors (the four positions plus the ball's velocity, `pong.detect_symbols`: the
   thesis's "improved detector choices") with `+, -, *` and the actuator's saturation `sat`
   (`pong.SAT`), and, in full mode, as in the thesis: the four positions alone
   and `+, -, *`;
   the 3 best programs are reported and annotated on the log-error plot, next to the
   proportional controller `(move (* k (- ball-y agent)))` with k fitted on the same trace.
4. Games played with the greedy policy of the programs (the nearest of move(1), move(0),
   move(-1)), the best one's move(sign theta) and real move(theta), the references (the
   fitted proportional controller, greedy and at full speed = a ball tracker, and a
   hand-written lead controller on the motion detectors), the DQN and a random policy; the
   scores (agent minus opponent points, games to 21) are compared with the thesis (program
   11.1, DQN 18.9: 59%).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import jax
import numpy as np

from benchmarks import Setting, pong, register

PRETRAINED = Path(pong.__file__).resolve().parent / "pretrained"


def _score_row(name, res, dqn_mean=None):
    sc = np.asarray(res.score, np.float64)
    row = {"policy": name, "games": int(sc.size), "mean_score": float(sc.mean()),
           "sem": float(sc.std(ddof=1) / np.sqrt(sc.size)) if sc.size > 1 else 0.0,
           "win_rate": float(np.mean(sc > 0)),
           "mean_steps": float(np.mean(np.asarray(res.steps)))}
    if dqn_mean is not None:
        row["vs_dqn"] = float(sc.mean() / dqn_mean) if dqn_mean > 0 else float("nan")
    return row


@register(
    "pimachine-dqn", cost=65,
    description="pi-machine explains a DQN playing Pong from one game; scores of the induced "
                "program's greedy policy vs the DQN and random (100 games)",
    thesis="sec. 5.5.2, Fig. 42",
    settings={
        "games": Setting(10, 100, "Pong games played per policy"),
        "iterations": Setting(10, 60, "A* iterations of each induction"),
        "seconds": Setting(30.0, 600.0, "wall budget of each induction (s)"),
    },
)
def run(ctx):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from jaxabs import pimachine as pm

    quick = ctx.quick
    num_games = ctx.settings["games"]
    max_iterations = ctx.settings["iterations"]
    max_seconds = ctx.settings["seconds"]
    env = pong.Pong()
    timings, notes = {}, []

    # -- 1. the DQN (committed checkpoint) and its learning curve
    network, params, step = pong.load_dqn(PRETRAINED / "dqn_pong.msgpack", env)
    curve = json.loads((PRETRAINED / "dqn_pong_curve.json").read_text())
    ctx.log(f"DQN checkpoint: {step} updates ({curve.get('device', '?')})")

    def dqn_policy(key, obs):
        return pong.greedy_actions(network, params, obs)

    fig, ax = plt.subplots(figsize=(5.5, 3.5))
    ax.plot(np.asarray(curve["env_steps"]) / 1e6, curve["score21"], "-", lw=1.2,
            label="training (epsilon-greedy), score per 21 points")
    if "eval_env_steps" in curve:
        ax.plot(np.asarray(curve["eval_env_steps"]) / 1e6, curve["eval_score"], "o",
                label="greedy, 100 games")
    ax.axhline(0, color="k", lw=0.5)
    ax.set_xlabel("agent steps (millions; frame skip 2)")
    ax.set_ylabel("game score (agent - opponent)")
    ax.set_ylim(-21.5, 21.5)
    ax.set_title(f"DQN learning curve, Pong 32x32 ({curve.get('device', '')})")
    ax.legend(fontsize=8, loc="lower right")
    ax.grid(alpha=0.3)
    ctx.savefig(fig, "learning_curve")

    # -- 2. one game of the DQN as a trace of detected symbols
    t0 = time.perf_counter()
    record = pong.record_game(env, dqn_policy, key=jax.random.key(2024))
    full = pong.make_trace(record)
    trace = pong.make_trace(record, context="approaching")
    timings["record_game_s"] = time.perf_counter() - t0
    sym = record.symbols
    inside = (sym[:, 2] >= 0) & (sym[:, 2] < env.config.size)
    det = np.concatenate([full.variables[n] for n in pong.POSITION_NAMES], axis=1)
    err = np.abs(det - sym[:, :4])
    det_err = {"agent": float(err[:, 0].max()), "opponent": float(err[:, 1].max()),
               "ball": float(err[inside, 2:].max())}
    theta = trace.thetas[:, 0]
    ctx.log(f"recorded game: {len(full.actions)} steps, score {record.score}, "
            f"{len(theta)} with the ball approaching; detector max error {det_err}")

    # -- 3. induce programs from the single game (f = C + L, eq. 56 as in the thesis), once
    # with the motion detectors (positions + ball velocity) and, in full mode, once with the
    # thesis's four position detectors alone
    # ours: motion detectors and the actuator's saturation `sat`; the thesis: four positions
    # and its functions + - *
    detector_sets = [("motion", pong.SYMBOL_NAMES, pong.PONG_FUNCTIONS, 1.0)]
    if not quick:
        detector_sets.append(("positions", pong.POSITION_NAMES, pm.THESIS_FUNCTIONS, 0.5))
    t_len = len(theta)
    results, rows = {}, []
    for set_name, names, functions, share in detector_sets:
        pm_trace = pong.to_pm_trace(trace, names=names)
        spec = pm.Spec(actions={"move": 1}, functions=functions, loss_weight=1.0)
        res = pm.induce(pm_trace, spec, key=jax.random.key(0), max_iterations=max_iterations,
                        max_seconds=share * max_seconds)
        results[set_name] = res
        timings[f"induce_{set_name}_s"] = res.seconds
        timings[f"induce_{set_name}_compile_s"] = res.compile_seconds
        for rank, s in enumerate(list(res.best)[:3], 1):
            rows.append({"detectors": set_name, "rank": rank, "program": str(s.program),
                         "loss_L": float(s.loss), "mean_error": float(s.loss) / t_len,
                         "complexity": float(s.complexity), "iteration": int(s.iteration)})
            ctx.log(f"[{set_name}] #{rank} {s.program}  L={s.loss:.4g} (it {s.iteration})")
    res = results["motion"]
    best = list(res.best)[:3]
    pm_trace = pong.to_pm_trace(trace)

    # references: the proportional controller the thesis reads (k fitted by grid on L), and
    # a hand-written lead controller on the motion detectors (what these symbols allow)
    d = trace.variables["ball-y"][:, 0] - trace.variables["agent"][:, 0]
    ks = np.linspace(0.0, 1.0, 201)
    losses = np.abs(ks[:, None] * d[None, :] - theta[None, :]).sum(1)
    k_p = float(ks[int(np.argmin(losses))])
    p_ctrl = pm.parse(f"(move (* {k_p:.4g} (- ball-y agent)))")
    _, th_p = pm.execute(p_ctrl, pm_trace)
    p_loss = float(np.abs(th_p[:, 0] - theta).sum())
    const_loss = float(np.abs(theta).sum())
    lead = pm.parse("(move (- (+ ball-y (* 2.0 ball-vy)) agent))")
    ctx.log(f"reference {p_ctrl}: L={p_loss:.4g}; move(0): L={const_loss:.4g}")

    # -- 4. play: programs' greedy policies, the DQN, random, a tracker
    keyp = jax.random.key(7)
    t0 = time.perf_counter()
    r_dqn = pong.play(env, dqn_policy, key=keyp, num_games=num_games)
    timings["play_dqn_s"] = time.perf_counter() - t0
    dqn_mean = float(np.mean(np.asarray(r_dqn.score)))
    table = [_score_row("DQN (greedy)", r_dqn)]

    def play_program(label, program, mode="nearest"):
        pol = pong.detector_policy(pong.program_theta_fn(program), mode=mode)
        r = pong.play(env, pol, key=keyp, num_games=num_games,
                      continuous=(mode == "continuous"))
        table.append(_score_row(label, r, dqn_mean))
        return table[-1]["mean_score"]

    for set_name, res_s in results.items():
        for rank, s in enumerate(list(res_s.best)[:3], 1):
            sc = play_program(f"[{set_name}] program #{rank} greedy: {s.program}", s.program)
            next(r for r in rows if r["detectors"] == set_name
                 and r["rank"] == rank)["greedy_score"] = sc
    # the best program's other readings: its direction at full speed, its own real theta
    sign_score = play_program("[motion] program #1, move(sign theta)", best[0].program, "sign")
    play_program("[motion] program #1, move(theta) continuous", best[0].program, "continuous")
    play_program(f"reference greedy: {p_ctrl}", p_ctrl)
    play_program(f"reference move(sign theta): {p_ctrl} (the ball tracker)", p_ctrl, "sign")
    lead_score = play_program(f"hand-written lead controller, move(sign theta): {lead}", lead,
                              "sign")
    table.append(_score_row("random", pong.play(env, pong.random_policy, key=keyp,
                                                num_games=num_games), dqn_mean))
    for r in table:
        ctx.log(f"{r['policy']}: {r['mean_score']:.2f} +- {r['sem']:.2f}")

    # -- 5. log-error plot with the 3 best programs annotated (Fig. 42, bottom)
    h = res.history
    it = np.asarray(h["iteration"])
    popped = np.asarray(h["popped_loss"], np.float64) / t_len
    best_l = np.asarray(h["best_loss"], np.float64) / t_len
    fig, ax = plt.subplots(figsize=(7, 4))
    ok = np.isfinite(popped)
    ax.plot(it[ok], np.log(popped[ok]), ".-", color="0.6", lw=0.8, label="popped candidate")
    ax.plot(it, np.log(best_l), "-", color="C0", lw=1.5,
            label="lowest L so far (any complexity)")
    for rank, s in enumerate(best, 1):
        y = np.log(float(s.loss) / t_len)
        ax.plot([s.iteration], [y], "o", color=f"C{rank}", ms=7)
        ax.annotate(f"#{rank} {s.program}", (s.iteration, y), textcoords="axes fraction",
                    xytext=(0.02, 0.5 - 0.08 * rank), fontsize=7, color=f"C{rank}",
                    arrowprops={"arrowstyle": "-", "color": f"C{rank}", "lw": 0.6})
    ax.set_xlabel("iteration")
    ax.set_ylabel("log mean action error  log(L / T)")
    ax.axhline(np.log(p_loss / t_len), color="k", ls="--", lw=0.8,
               label=f"reference {p_ctrl}")
    ax.set_title(f"pi-machine on one DQN Pong game (ball approaching, T = {t_len}; "
                 "3 best by f = C + L)", fontsize=10)
    ax.legend(fontsize=8, loc="upper right")
    ax.grid(alpha=0.3)
    ctx.savefig(fig, "log_error")

    prog_mean = table[1]["mean_score"]
    ratio = prog_mean / dqn_mean if dqn_mean > 0 else float("nan")
    notes += [
        "Pong is our own pure-JAX game (gymnax is not a dependency): 32x32 frames, 4 stacked, "
        "opponent AI tracking the ball at 0.5 px/step, ball speeding up at each hit, games to 21",
        f"DQN checkpoint from {curve.get('device', '?')}, {step} updates, "
        f"{curve.get('env_steps_total', '?')} env steps",
        "scores: agent minus opponent points per game (Atari convention); thesis: program "
        "11.1, DQN 18.9 (59%), human 9.3 on Atari Pong",
        f"the trace is one game ({len(full.actions)} steps), context 'ball approaching' "
        f"({t_len} steps); L is the sum over steps of |theta_hat - theta| (eq. 55, "
        "sigma_len = 0), mean_error = L / T; A* priority f = C + L (eq. 56)",
        "detectors 'motion': the thesis's four positions plus the ball's velocity from the two "
        "newest frames (pong.detect_symbols), functions + - * sat (sat: clip to [-1, 1], the "
        "paddle's speed range); 'positions' (full mode): the thesis's four and + - *",
        "greedy: the action nearest to the program's theta (0 for |theta| < 1/2); "
        "move(sign theta): the direction it points to at full speed",
    ]
    return {
        "table": table,
        "metrics": {
            "dqn_score": dqn_mean,
            "best_program": str(best[0].program) if best else "",
            "best_program_score": prog_mean,
            "program_over_dqn": ratio,
            "thesis_program_over_dqn": 11.1 / 18.9,
            "best_program_sign_score": sign_score,
            "best_program_sign_over_dqn": sign_score / dqn_mean if dqn_mean > 0 else float("nan"),
            "random_score": table[-1]["mean_score"],
            "tracker_score": table[-3]["mean_score"],
            "lead_controller_score": lead_score,
            "induce_iterations": {k: r.iterations for k, r in results.items()},
            "trace_steps": t_len,
            "game_steps": len(full.actions),
            "reference_p_controller": str(p_ctrl),
            "reference_p_controller_loss": p_loss,
            "move0_loss": const_loss,
            "trace_game_score": record.score,
            "detector_max_error_px": det_err,
            "programs": rows,
        },
        "timings": timings,
        "notes": notes,
    }
