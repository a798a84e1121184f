"""Suite `bridge`: cost of calling a host (Python/numpy) program inside a jitted rollout.

A 200-step `lax.scan` of a linear system `x' = A x + B u` whose controller
`u = -K x` is either pure JAX (the fast path) or the same controller in numpy
wrapped with `jaxabs.host_program` (one `pure_callback` per step for the whole
batch). The difference per step is the bridge's overhead.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

import jaxabs
from benchmarks import register

STEPS = 200
# The thesis's cart-pole LQR gain (eq. 50) on a 4-dim state, with a discretised
# double-integrator-like system so the rollout stays bounded.
_K = np.array([[-1.0, -2.25, -30.74, -7.07]], np.float32) * 1e-3
_A = (np.eye(4) + 0.02 * np.diag(np.ones(3), 1)).astype(np.float32)
_B = np.array([[0.0], [0.02], [0.0], [0.02]], np.float32)


def _numpy_lqr(x: np.ndarray) -> np.ndarray:
    return -(x @ _K.T)  # float32 in, float32 out


def _rollout(program):
    A, B = jnp.asarray(_A), jnp.asarray(_B)

    def run(x0):  # x0: [B, 4]
        def step(x, _):
            u = program(x)  # [B, 1]
            x = x @ A.T + u @ B.T
            return x, u[:, 0]

        x, us = jax.lax.scan(step, x0, None, length=STEPS)
        return x, us

    return run


@register(
    "bridge", cost=3, exclusive=True,
    description="host-program (pure_callback) overhead per step vs pure JAX, 200-step jitted scan",
    thesis="sec. 4.3 (black-box programs)",
)
def run(ctx):
    host = jaxabs.host_program(_numpy_lqr, (1,), jnp.float32, name="numpy_lqr")
    K = jnp.asarray(_K)
    pure = lambda x: -(x @ K.T)
    repeats, min_time = (2, 0.05) if ctx.quick else (5, 0.3)
    rows, timings = [], {}
    for b in (1, 64, 1024):
        x0 = jax.random.normal(jax.random.key(b), (b, 4), jnp.float32) * 0.05
        out_p, t_p = ctx.time_jitted(_rollout(pure), x0, repeats=repeats, min_time=min_time)
        out_h, t_h = ctx.time_jitted(_rollout(host), x0, repeats=repeats, min_time=min_time)
        np.testing.assert_allclose(np.asarray(out_h[1]), np.asarray(out_p[1]), rtol=1e-4, atol=1e-6)
        per_p, per_h = t_p["run_s"] / STEPS, t_h["run_s"] / STEPS
        rows.append(
            {
                "batch": b,
                "pure_us_per_step": per_p * 1e6,
                "host_us_per_step": per_h * 1e6,
                "overhead_us_per_step": (per_h - per_p) * 1e6,
                "host/pure": per_h / per_p,
                "host_env_steps_per_s": b / per_h,
                "compile_pure_s": t_p["compile_s"],
                "compile_host_s": t_h["compile_s"],
            }
        )
        timings[f"B{b}"] = {"pure": t_p, "host": t_h}
        ctx.log(f"B={b}: pure {per_p * 1e6:.1f} us/step, host {per_h * 1e6:.1f} us/step")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.5))
    bs = [r["batch"] for r in rows]
    ax.loglog(bs, [r["pure_us_per_step"] for r in rows], "o-", label="pure JAX program")
    ax.loglog(bs, [r["host_us_per_step"] for r in rows], "s-", label="host program (callback)")
    ax.set_xlabel("batch (environments)")
    ax.set_ylabel("µs per rollout step")
    ax.set_title(f"host-program bridge, {STEPS}-step jitted scan ({jax.devices()[0].device_kind})")
    ax.legend()
    ax.grid(True, which="both", alpha=0.3)
    ctx.savefig(fig, "overhead")
    big = rows[-1]
    return {
        "table": rows,
        "timings": timings,
        "metrics": {
            "overhead_us_per_step_B1": rows[0]["overhead_us_per_step"],
            "host_over_pure_B1024": big["host/pure"],
        },
        "notes": [
            "one host call per step for the whole batch (vmap_method='expand_dims'); "
            "host and pure outputs checked equal"
        ],
    }
