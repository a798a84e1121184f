"""Suite `reliability`: every bad-input and fault case, expected vs observed behaviour.

Each case runs something a user could get wrong (or a program that misbehaves)
and checks that jaxabs answers with the documented exception and a message
that names the culprit. The table has one row a case: pass/fail.
"""

from __future__ import annotations

import re
import shutil
import tempfile
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import jaxabs
from benchmarks import register
from benchmarks.suites._reliability_cases import (
    CLASSES,
    FAULT,
    LATE,
    PENDING_ELSEWHERE,
    RAW,
    SILENT,
    Case,
    _Bandit,
    _free_network,
    case_class,
    subpackage_cases,
)


def _host(fn, shape=(1,), dtype=jnp.float32, **kw):
    return jaxabs.host_program(fn, shape, dtype, **kw)


def _call(prog, x):
    return jax.block_until_ready(jax.jit(prog)(x))


def _raise(s):
    raise ZeroDivisionError("boom")


def hang(s):
    """A program that takes 1 s a call (its worker thread ends on its own)."""
    time.sleep(1.0)
    return np.zeros((s.shape[0], 1), np.float32)


def _scratch(workdir: Path | None, name: str) -> Path:
    """A fresh folder under `workdir` (the suite's output folder) or a temporary one."""
    if workdir is None:
        return Path(tempfile.mkdtemp(prefix=f"jaxabs-reliability-{name}-"))
    path = Path(workdir) / name
    path.mkdir(parents=True, exist_ok=True)
    return path


def _ckpt_cases(workdir: Path | None = None) -> list[Case]:
    tmp = _scratch(workdir, "checkpoints")
    tree = {"w": jnp.ones((2, 3)), "step": jnp.zeros([], jnp.int32)}
    good = jaxabs.save_checkpoint(tmp / "good.msgpack", tree, step=3)
    trunc = tmp / "trunc.msgpack"
    trunc.write_bytes(good.read_bytes()[: len(good.read_bytes()) // 2])
    garbage = tmp / "garbage.msgpack"
    garbage.write_bytes(b"\x00\x01garbage")
    flipped = tmp / "flipped.msgpack"
    data = bytearray(good.read_bytes())
    data[len(data) // 3] ^= 0xFF
    flipped.write_bytes(bytes(data))
    other = {"w": jnp.ones((3, 3)), "step": jnp.zeros([], jnp.int32)}
    ints = {"w": jnp.ones((2, 3), jnp.int32), "step": jnp.zeros([], jnp.int32)}
    edited = _forge(tmp / "ckpt_5.msgpack", {"step": -5, "tree": {}, "meta": {}})
    stray = tmp / "stray"
    stray.mkdir(exist_ok=True)
    jaxabs.save_checkpoint(stray / "ckpt_2.msgpack", tree, step=2)
    for name in ("ckpt_²³.msgpack", "ckpt_9.msgpack.bak", "notes.txt"):
        (stray / name).write_text("x")
    orphans = tmp / "orphans"
    orphans.mkdir(exist_ok=True)
    (orphans / "ckpt_1.msgpack.x1y2.tmp").write_bytes(b"partial")
    file = tmp / "a_file"
    file.write_text("x")

    def save_after_orphan():
        jaxabs.save_checkpoint(orphans / "ckpt_1.msgpack", tree, step=1)
        return sorted(p.name for p in orphans.iterdir())

    def train_into_file():
        from jaxabs import perceptor as pc  # noqa: PLC0415

        cfg = pc.TrainConfig(iterations=1, num_episodes=2, episode_length=1, hidden=8,
                             checkpoint_dir=str(file), verbose=False)
        return pc.train(_Bandit(), None, symbols=pc.GaussianSymbols(1), key=jax.random.key(0),
                        config=cfg)

    def resume_other_program():
        from jaxabs import perceptor as pc  # noqa: PLC0415

        run_dir = tmp / "resume_other"

        def run(program, n):
            cfg = pc.TrainConfig(iterations=n, num_episodes=2, episode_length=1, hidden=8,
                                 checkpoint_dir=str(run_dir), verbose=False)
            return pc.train(_Bandit(), program, symbols=pc.GaussianSymbols(1),
                            key=jax.random.key(0), config=cfg, network=_free_network())

        run(lambda s: s + 1.0, 1)
        return run(lambda s: s + 2.0, 2)  # the same code shape and name, another constant

    cases = [
        Case("pc.train", "resume a checkpoint of another program", ValueError,
             r"ckpt_1\.msgpack was written by a different training .*refusing to resume",
             resume_other_program, cls=SILENT),
        Case("checkpoint", "float leaf into an int target", ValueError,
             r"field `tree\['w'\]` has dtype float32, the target expects int32",
             lambda: jaxabs.restore_checkpoint(good, ints), cls=SILENT),
        Case("checkpoint", "hand-edited negative step", ValueError,
             r"ckpt_5\.msgpack: field `step` must be an int >= 0, got int -5",
             lambda: jaxabs.read_checkpoint_meta(edited), cls=RAW),
        Case("checkpoint", "stray files in the folder", None, "ckpt_2.msgpack (the rest ignored)",
             lambda: jaxabs.latest_checkpoint(stray), cls=RAW,
             check=lambda p: p is not None and p.name == "ckpt_2.msgpack",
             show=lambda p: f"latest: {getattr(p, 'name', p)}"),
        Case("checkpoint", "orphan temporary file of an interrupted save", None,
             "removed by the next save", save_after_orphan, cls=FAULT,
             check=lambda names: names == ["ckpt_1.msgpack"],
             show=lambda names: f"folder holds {names}"),
        Case("checkpoint", "save under a file", ValueError, r"whose parent .* is a file",
             lambda: jaxabs.save_checkpoint(file / "c.msgpack", tree), cls=LATE),
        Case("pc.train", "checkpoint_dir is a file", ValueError,
             r"train: `config.checkpoint_dir` must be a directory, got .*an existing file",
             train_into_file, cls=LATE),
    ]
    return cases + [
        Case(
            "checkpoint",
            "truncated file",
            ValueError,
            r"trunc\.msgpack",
            lambda: jaxabs.restore_checkpoint(trunc, tree),
        ),
        Case(
            "checkpoint",
            "garbage file",
            ValueError,
            r"not a (valid|jaxabs) checkpoint",
            lambda: jaxabs.restore_checkpoint(garbage, tree),
        ),
        Case(
            "checkpoint",
            "target of another shape",
            ValueError,
            r"shape",
            lambda: jaxabs.restore_checkpoint(good, other),
        ),
        Case(
            "checkpoint",
            "missing file",
            FileNotFoundError,
            r"no checkpoint at",
            lambda: jaxabs.restore_checkpoint(tmp / "none.msgpack", tree),
        ),
        Case(
            "checkpoint",
            "one corrupted byte",
            ValueError,
            r"corrupted \(checksum mismatch\)",
            lambda: jaxabs.restore_checkpoint(flipped, tree),
        ),
    ]


def _forge(path: Path, body: dict) -> Path:
    """A hand-edited checkpoint: valid format and checksum around an edited body."""
    import hashlib  # noqa: PLC0415

    from flax import serialization  # noqa: PLC0415

    raw = serialization.msgpack_serialize(body)
    path.write_bytes(serialization.msgpack_serialize(
        {"format": "jaxabs-checkpoint-1", "sha256": hashlib.sha256(raw).hexdigest(), "body": raw}))
    return path


def foundation_cases(workdir: Path | None = None) -> list[Case]:
    cases = [
        Case(
            "host_program",
            "program raises",
            Exception,
            r"'_raise' raised ZeroDivisionError",
            lambda: _call(_host(_raise), jnp.zeros((2, 3))),
        ),
        Case(
            "host_program",
            "wrong output shape",
            Exception,
            r"'bad'.*shape \(2, 2\), expected \(2, 1\)",
            lambda: _call(
                _host(lambda s: np.zeros((2, 2), np.float32), name="bad"), jnp.zeros((2, 3))
            ),
        ),
        Case(
            "host_program",
            "wrong output dtype",
            Exception,
            r"dtype float64, expected float32",
            lambda: _call(_host(lambda s: np.zeros((2, 1))), jnp.zeros((2, 3))),
        ),
        Case(
            "host_program",
            "NaN actions",
            Exception,
            r"non-finite actions",
            lambda: _call(_host(lambda s: np.full((2, 1), np.nan, np.float32)), jnp.zeros((2, 3))),
        ),
        Case(
            "host_program",
            "hangs past its time limit",
            Exception,
            r"'hang' did not return within 0.2 s",
            lambda: _call(_host(hang, timeout=0.2), jnp.zeros((2, 3))),
        ),
        Case(
            "host_program",
            "fn not callable",
            TypeError,
            r"`fn` must be callable",
            lambda: jaxabs.host_program(3, (1,), jnp.float32),
        ),
        Case(
            "host_program",
            "scalar symbols (no batch axis)",
            ValueError,
            r"batch axis",
            lambda: _host(lambda s: s)(jnp.float32(1.0)),
        ),
        Case(
            "sharding",
            "batch not divisible by devices",
            ValueError,
            r"different batch sizes",
            lambda: jaxabs.shard_batch({"a": jnp.zeros((4, 1)), "b": jnp.zeros((3, 1))}),
        ),
        Case(
            "progress",
            "chunk_size 0",
            ValueError,
            r"`chunk_size` must be an int >= 1",
            lambda: jaxabs.run_chunked(lambda s, n: (s, {}), 0, 3, chunk_size=0),
        ),
    ]
    cases += _ckpt_cases(workdir)
    return cases


def run_case(case: Case) -> dict:
    t0 = time.perf_counter()
    try:
        out = case.run()
        if case.expected is None:
            ok = bool(case.check(out))
            observed = case.show(out) if case.show is not None else (
                "as expected" if ok else f"returned {str(out)[:80]}")
        else:
            observed, ok = f"no error (returned {str(out)[:60]})", False
    except Exception as e:  # noqa: BLE001 - the point is to see what comes out
        lines = [ln.strip() for ln in str(e).strip().splitlines()]
        # jax wraps errors raised in host callbacks: show our own line, not the wrapper's.
        ours = [ln for ln in lines if "HostProgramError: " in ln]
        msg = ours[-1].split(": ", 1)[1] if ours else (lines[0] if lines else "")
        # jax wraps callback errors; search the whole text for the pattern.
        ok = case.expected is not None and isinstance(e, case.expected) \
            and re.search(case.pattern, str(e), re.S) is not None
        observed = f"{type(e).__name__}: {msg[:110]}"
    return {
        "class": case_class(case),
        "area": case.area,
        "case": case.name,
        "expected": case.pattern if case.expected is None
        else f"{case.expected.__name__} /{case.pattern}/",
        "observed": observed,
        "pass": "PASS" if ok else "FAIL",
        "ms": (time.perf_counter() - t0) * 1e3,
    }


def determinism_cases(quick: bool = True, workdir: Path | None = None) -> list[Case]:
    """Same key -> same result, eager == jit, resumable runs (the heavy ones unless quick)."""
    from benchmarks.suites import _reliability_runs as R

    def eager_vs_jit():
        a, b = R.eager_vs_jit_batch(R.induce_with_batch(0)[1])
        return max(float(np.max(np.abs(np.asarray(x) - np.asarray(y)) /
                             (1e-6 + np.abs(np.asarray(y)))))
                   for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b),
                                   strict=True))

    def induce_resume():
        from jaxabs import pimachine as pm  # noqa: PLC0415

        t = np.linspace(0.0, 1.0, 100)
        x, v = np.cos(2.0 * t), -2.0 * np.sin(2.0 * t)
        trace = pm.Trace({"x": x, "v": v}, ["accel"] * 100, -4.0 * x - 0.5 * v)
        spec = pm.Spec(actions={"accel": 1}, e_max=5e-3)
        root = _scratch(workdir, "induce_resume")
        full, part = root / "full", root / "part"
        a = pm.induce(trace, spec, key=jax.random.key(3), max_iterations=10,
                      checkpoint_dir=str(full), checkpoint_every=1)
        first = min(full.glob("ckpt_*.msgpack"), key=lambda p: int(p.stem.split("_")[1]))
        part.mkdir()
        shutil.copy(first, part / first.name)
        b = pm.induce(trace, spec, key=jax.random.key(3), max_iterations=10,
                      checkpoint_dir=str(part), checkpoint_every=1)
        return a, b, first.name

    seg = lambda k: R.segments_run(k, method="is")  # noqa: E731
    cases = [
        Case("resume", "pm.induce: resume from the 1st search checkpoint", None,
             "same program, loss, pops and evaluations as the uninterrupted search",
             induce_resume,
             check=lambda r: (str(r[0].program) == str(r[1].program) and r[0].loss == r[1].loss
                              and r[0].history["popped"] == r[1].history["popped"]
                              and r[0].evaluations == r[1].evaluations),
             show=lambda r: f"resumed from {r[2]}: {r[1].program} after {r[1].iterations} "
                            f"it; identical: {str(r[0].program) == str(r[1].program)}"),
        Case("determinism", "pm.induce: same key twice", None,
             "bitwise-identical program, loss, k best, history",
             lambda: (R.induce_run(0), R.induce_run(0)), check=lambda r: R.same(*r),
             show=lambda r: f"{r[0]['induce_program'].item()} twice; identical: {R.same(*r)}"),
        Case("determinism", "pm.induce: another key", None, "other optimised losses",
             lambda: (R.induce_run(0), R.induce_run(1)),
             check=lambda r: not np.array_equal(r[0]["induce_best_loss"],
                                                r[1]["induce_best_loss"]),
             show=lambda r: f"best L {r[0]['induce_best_loss'][0]:.6g} vs "
                            f"{r[1]['induce_best_loss'][0]:.6g}"),
        Case("determinism", "glide.infer_segments (IS): same key twice", None,
             "bitwise-identical cuts, weights, ESS", lambda: (seg(0), seg(0)),
             check=lambda r: R.same(*r),
             show=lambda r: f"cuts {r[0]['seg_is_cuts'].tolist()} twice; identical: "
                            f"{R.same(*r)}"),
        Case("determinism", "pi-machine candidate batch: eager vs jit", None,
             "losses and outputs within rel. 1e-5", eager_vs_jit, check=lambda d: d < 1e-5,
             show=lambda d: f"max rel. difference {d:.2g}"),
    ]
    if quick:
        return cases
    tmp = _scratch(workdir, "runs")

    def four_devices():
        out = tmp / "four.npz"
        proc = R.launch_four_devices(out)
        log, _ = proc.communicate(timeout=600)
        if proc.returncode:
            raise RuntimeError(log[-2000:])
        d = dict(np.load(out))
        return d

    def four_ok(d):
        close = lambda a, b: np.allclose(a, b, rtol=1e-5, atol=1e-6)  # noqa: E731
        return (int(d["device_count"]) == 4 and int(d["opt_sharded_devices"]) == 4
                and close(d["opt_sharded_loss"], d["opt_single_loss"])
                and close(d["opt_sharded_params"], d["opt_single_params"])
                and close(d["is_sharded_log_weights"], d["is_single_log_weights"])
                and close(d["is_single_log_weights"],
                          R.importance_run(shard=False)["is_single_log_weights"]))

    cases += [
        Case("determinism", "pc.train: same key twice", None, "bitwise-identical parameters",
             lambda: ({k: v for k, v in R.train_run_cached(0).items()
                       if k != "train_params_steps"}, R.train_run(0)),
             check=lambda r: R.same(*r),
             show=lambda r: f"{r[0]['train_params'].size} params; identical: {R.same(*r)}"),
        Case("resume", "pc.train: SIGKILL after 1st checkpoint, resume", None,
             "killed mid-way (-9), final params and key == uninterrupted",
             lambda: R.kill_and_resume(tmp / "kill"),
             check=lambda r: r["rc"] == -9 and 1 <= r["killed_at"] < 3 and r["same_params"]
             and r["same_key"],
             show=lambda r: f"rc {r['rc']} at step {r['killed_at']}/3; params identical: "
                            f"{r['same_params']}, key identical: {r['same_key']}"),
        Case("resume", "pc.train: host program raises in update 2", None,
             "error names the program; checkpoint of update 1 kept",
             lambda: R.host_fault_in_training(tmp / "fault"),
             check=lambda r: "'flaky-lqr' raised RuntimeError: sensor dropout" in r[0]
             and r[1] == [1],
             show=lambda r: f"checkpoints {r[1]}; "
                            + next((ln.strip() for ln in r[0].splitlines()
                                    if "flaky-lqr" in ln), r[0])[:100]),
        Case("sharding", "4 fake CPU devices vs 1 (optimiser batch, IS)", None,
             "sharded == single within 1e-5; 4-device process == this one", four_devices,
             check=four_ok,
             show=lambda d: f"{int(d['device_count'])} devices; max abs(sharded - single) loss "
                            f"{np.abs(d['opt_sharded_loss'] - d['opt_single_loss']).max():.2g}"),
    ]
    return cases


def all_cases(quick: bool = True, workdir: Path | None = None) -> list[Case]:
    """Every case; files they write go under `workdir` (default: temporary folders)."""
    return (foundation_cases(workdir) + subpackage_cases()
            + determinism_cases(quick, workdir))


@register(
    "reliability", cost=42,
    description="bad-input and fault cases: expected vs observed errors",
    thesis="(engineering; issue 9)",
)
def run(ctx):
    scratch = Path(ctx.out_dir) / "reliability_scratch"  # nothing is written elsewhere
    rows = [run_case(c) for c in all_cases(quick=ctx.quick, workdir=scratch)]
    rows.sort(key=lambda r: CLASSES.index(r["class"]))  # grouped by failure class (stable)
    shutil.rmtree(scratch, ignore_errors=True)
    failed = [r for r in rows if r["pass"] != "PASS"]
    for r in failed:
        ctx.log(f"FAIL {r['area']}: {r['case']}: {r['observed']}")
    by_area: dict[str, list[dict]] = {}
    for r in rows:
        by_area.setdefault(r["area"].split(".")[0].split(" ")[0], []).append(r)
    summary = [{"area": a, "cases": len(rs), "passed": sum(r["pass"] == "PASS" for r in rs),
                "ms": sum(r["ms"] for r in rs)} for a, rs in by_area.items()]
    by_class = [{"class": c, "cases": sum(r["class"] == c for r in rows),
                 "passed": sum(r["class"] == c and r["pass"] == "PASS" for r in rows)}
                for c in CLASSES if any(r["class"] == c for r in rows)]
    notes = ["Rows are grouped by issue 24's failure classes (column `class`)." + (
             " Cases of these classes still to come with their subpackages' fixes: "
             + "; ".join(PENDING_ELSEWHERE) + "." if PENDING_ELSEWHERE else ""),
             "pm.induce resumes from a copied mid-run checkpoint (atomic writes make that "
             "the state a SIGKILL leaves); pc.train is SIGKILLed in a subprocess (full mode)."]
    if ctx.quick:
        notes.append("quick mode: pc.train determinism, SIGKILL/resume, host fault in "
                     "training and the 4-device run are in the full mode (and in "
                     "tests/reliability).")
    return {
        "table": rows,
        "tables": {"summary by class": by_class, "summary by area": summary},
        "metrics": {"cases": len(rows), "passed": len(rows) - len(failed)},
        "notes": notes,
    }
