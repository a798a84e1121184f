"""Mutation testing of the core modules: `python -m benchmarks.mutation` (not in the test run).

Each mutant changes one line of one library module (an AST node that lies on a single line:
a comparison, arithmetic or boolean operator swapped, a constant changed, a negation dropped,
two call arguments swapped, a returned value replaced by None) and is run against only the test
files mapped to that module (`TESTS`), in a scratch copy of the repository (the working tree is
never written), with a timeout. A mutant is *killed* when those tests fail (or time out) and
*survives* when they pass. Results go to a JSON file keyed by the module's content hash and the
mutation, so a rerun skips what is done and an edited module is run again; survivors that are
equivalent (no test can tell them apart) are listed with a reason in
`benchmarks/mutation_equivalents.json` and excluded from the score.

Why not mutmut or cosmic-ray (checked, versions 3.8 and 8.7): neither samples a seeded subset
of mutants per module; cosmic-ray mutates the files of the tree it runs in and takes one test
command per session (no per-module test selection); mutmut 3 runs one whole test selection
through its trampolines and has no sampling. This runner is ~300 lines and has all three.

How to run it. It is CPU-heavy (one pytest process per mutant, 10 s to 4 min each): run it
niced, on a sample, in pieces. The scope is `TESTS` (the issue-27 modules); `--modules` takes
path prefixes. `--per-module N --seed S` picks the same N mutants of a module every time, so
a run stopped (Ctrl-C, `kill`, or `--budget-minutes` reached) and started again with the same
arguments continues where it stopped; results accumulate in `results/mutation.json` (ignored
by git; `benchmarks/mutation_results.json` holds the last committed run: pass it as
`--results` to continue from it in another checkout). After adding tests, `--retry-survivors`
runs the survivors again, also those of an earlier version of the module, matched by line
text (a mutant killed stays killed when tests are only added, so only survivors need a
rerun). `--report` prints the per-module score and the survivors without running anything; a
survivor is either killed by a new test or argued equivalent in `mutation_equivalents.json`
(file, original and mutated line, reason). Killed-or-timed-out counts as killed.

    nice -n 15 python -m benchmarks.mutation --per-module 3 --seed 27 --budget-minutes 60
    nice -n 15 python -m benchmarks.mutation --modules jaxabs/glide --per-module 6 --seed 0
    nice -n 15 python -m benchmarks.mutation --retry-survivors --per-module 0   # survivors only
    python -m benchmarks.mutation --list --modules jaxabs/infer/_enumerate.py
    python -m benchmarks.mutation --report --results benchmarks/mutation_results.json
"""

from __future__ import annotations

import argparse
import ast
import copy
import hashlib
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
EQUIVALENTS = Path(__file__).with_name("mutation_equivalents.json")

# Module -> the test files (or pytest node ids) that guard it, relative to the repository root.
# Known-answer tests first: pytest runs files in the order given and stops at the first failure.
_KNOWN = "tests/glide/test_known_answers.py"
_GLIDE = ["tests/glide/test_dp.py", "tests/glide/test_model.py"]
_ROBUST = "tests/glide/test_robustness.py"   # impossible plans, priors, scale invariance
_IS = "tests/glide/test_mutation_kills_infer.py"   # IS summaries by hand
_INFER = "tests/infer/test_mutation_kills_infer.py"   # accessors, scaled sites, exact errors
_RL = ["tests/perceptor/test_known_answers_rl.py", "tests/perceptor/test_loss_pieces.py"]
TESTS: dict[str, list[str]] = {
    "jaxabs/perceptor/_train.py": [*_RL, "tests/perceptor/test_train.py"],
    "jaxabs/perceptor/_ppo.py": [*_RL, "tests/perceptor/test_baselines.py"],
    "jaxabs/perceptor/_symbols.py": ["tests/perceptor/test_mutation_kills_symbols.py",
                                     "tests/perceptor/test_symbols.py",
                                     "tests/perceptor/test_loss_pieces.py"],
    "jaxabs/pimachine/_interpreter.py": [
        "tests/pimachine/test_interpreter.py",
        "tests/pimachine/test_functions_ext.py::test_out_of_domain_is_finite_and_flagged"],
    "jaxabs/pimachine/_tape.py": ["tests/pimachine/test_mutation_kills_tape.py",
                                  "tests/pimachine/test_interpreter.py"],
    "jaxabs/pimachine/_optimise.py": ["tests/pimachine/test_interpreter.py",
                                      "tests/pimachine/test_search.py"],
    "jaxabs/pimachine/_search.py": ["tests/pimachine/test_search.py",
                                    "tests/pimachine/test_search_checkpoint.py"],
    "jaxabs/pimachine/_batched.py": ["tests/pimachine/test_mutation_kills_batched.py",
                                     "tests/pimachine/test_batched.py"],
    "jaxabs/pimachine/_dsl.py": ["tests/pimachine/test_mutation_kills_dsl.py",
                                 "tests/pimachine/test_dsl.py",
                                 "tests/pimachine/test_validation.py"],
    "jaxabs/glide/_model.py": _GLIDE,
    "jaxabs/glide/_dp.py": [_KNOWN, "tests/glide/test_dp.py"],
    "jaxabs/glide/_infer.py": [*_GLIDE, _ROBUST],
    "jaxabs/glide/_infer_alg1.py": [_IS, _KNOWN, *_GLIDE, _ROBUST],
    "jaxabs/glide/_infer_dp.py": [_KNOWN, *_GLIDE, _ROBUST],
    "jaxabs/glide/_infer_is_dp.py": [_IS, *_GLIDE, _ROBUST],
    "jaxabs/glide/_infer_mixture.py": ["tests/glide/test_mutation_kills_mixture.py", _KNOWN,
                                       *_GLIDE, _ROBUST, "tests/glide/test_pipeline.py"],
    "jaxabs/glide/_localise.py": ["tests/glide/test_mutation_kills_localise.py", _KNOWN,
                                  "tests/glide/test_model.py",
                                  "tests/glide/test_pipeline.py"],
    "jaxabs/infer/_importance.py": [_INFER, "tests/infer/test_importance.py",
                                    "tests/infer/test_nonfinite.py"],
    "jaxabs/infer/_weights.py": [_INFER, "tests/infer/test_weights.py",
                                 "tests/infer/test_nonfinite.py"],
    "jaxabs/infer/_enumerate.py": [
        _INFER, "tests/infer/test_enumerate_known.py",
        "tests/infer/test_importance.py::test_enumerate_masked_model_matches_exact_marginals",
        "tests/infer/test_importance.py::test_enumerate_shape_changing_model"],
    "jaxabs/infer/_examples.py": ["tests/infer/test_importance.py"],
    "jaxabs/_checkpoint.py": ["tests/test_mutation_kills_checkpoint.py", "tests/test_utilities.py",
                              "tests/reliability/test_checkpoint_trust.py"],
    "jaxabs/_host_program.py": ["tests/test_mutation_kills_host_program.py",
                                "tests/test_host_program.py"],
}

_CMP = {ast.Lt: ast.LtE, ast.LtE: ast.Lt, ast.Gt: ast.GtE, ast.GtE: ast.Gt, ast.Eq: ast.NotEq,
        ast.NotEq: ast.Eq, ast.Is: ast.IsNot, ast.IsNot: ast.Is, ast.In: ast.NotIn,
        ast.NotIn: ast.In}
_BIN = {ast.Add: ast.Sub, ast.Sub: ast.Add, ast.Mult: ast.Div, ast.Div: ast.Mult,
        ast.FloorDiv: ast.Div, ast.Mod: ast.FloorDiv, ast.Pow: ast.Mult, ast.BitAnd: ast.BitOr,
        ast.BitOr: ast.BitAnd}
_BOOL = {ast.And: ast.Or, ast.Or: ast.And}


@dataclass(frozen=True)
class Mutant:
    """One single-line change of a module: `line` (1-based) becomes `mutated`."""

    file: str       # path relative to the repository root
    line: int
    col: int
    kind: str       # compare | arith | bool | const | not | neg | args | return
    original: str   # the line before (stripped)
    mutated: str    # the line after (stripped)
    source: str     # the whole mutated module

    @property
    def ident(self) -> str:
        return f"{self.line}:{self.col}:{self.kind}:{self.mutated}"


def _variants(node: ast.AST):
    """(kind, replacement node) pairs for one node; the replacement is a modified deep copy."""
    if isinstance(node, ast.Compare) and len(node.ops) == 1 and type(node.ops[0]) in _CMP:
        new = copy.deepcopy(node)
        new.ops = [_CMP[type(node.ops[0])]()]
        yield "compare", new
    elif isinstance(node, ast.BinOp) and type(node.op) in _BIN:
        new = copy.deepcopy(node)
        new.op = _BIN[type(node.op)]()
        yield "arith", new
    elif isinstance(node, ast.BoolOp):
        new = copy.deepcopy(node)
        new.op = _BOOL[type(node.op)]()
        yield "bool", new
    elif isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.Not):
        yield "not", copy.deepcopy(node.operand)
    elif isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
        yield "neg", copy.deepcopy(node.operand)
    elif isinstance(node, ast.Constant) and type(node.value) in (bool, int, float):
        v = node.value
        if isinstance(v, bool):
            alt = not v
        elif v == 0:
            alt = type(v)(1)
        elif isinstance(v, int):
            alt = v + 1
        else:
            alt = v * 2.0
        yield "const", ast.Constant(alt)
    elif isinstance(node, ast.Call) and len(node.args) >= 2 and not any(
            isinstance(a, ast.Starred) for a in node.args[:2]):
        new = copy.deepcopy(node)
        new.args[0], new.args[1] = new.args[1], new.args[0]
        yield "args", new
    elif isinstance(node, ast.Return) and node.value is not None and not (
            isinstance(node.value, ast.Constant) and node.value.value is None):
        new = copy.deepcopy(node)
        new.value = ast.Constant(None)
        yield "return", new


def _skipped(tree: ast.Module) -> set[int]:
    """ids of nodes never mutated: docstrings, annotations, `__all__` and decorators."""
    skip: set[int] = set()

    def mark(n):
        for m in ast.walk(n):
            skip.add(id(m))

    for n in ast.walk(tree):
        body = getattr(n, "body", None)
        if isinstance(body, list) and body and isinstance(body[0], ast.Expr) and isinstance(
                body[0].value, ast.Constant) and isinstance(body[0].value.value, str):
            mark(body[0])
        if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)):
            for d in n.decorator_list:
                mark(d)
            if n.returns is not None:
                mark(n.returns)
        if isinstance(n, ast.arg) and n.annotation is not None:
            mark(n.annotation)
        if isinstance(n, ast.AnnAssign):
            mark(n.annotation)
        if isinstance(n, ast.Assign) and any(getattr(t, "id", "") == "__all__" for t in n.targets):
            mark(n)
    return skip


def mutants(path: str | Path, root: Path = ROOT) -> list[Mutant]:
    """Every one-line mutant of the module at `path`, in source order."""
    path = Path(path)
    rel = str(path.resolve().relative_to(root.resolve())) if path.is_absolute() else str(path)
    text = (root / rel).read_text()
    lines = text.splitlines(keepends=True)
    tree = ast.parse(text)
    skip = _skipped(tree)
    out, seen = [], set()
    for node in ast.walk(tree):
        if id(node) in skip or not hasattr(node, "lineno") or node.lineno != node.end_lineno:
            continue
        ln, c0, c1 = node.lineno, node.col_offset, node.end_col_offset
        old = lines[ln - 1]
        for kind, new in _variants(node):
            rep = ast.unparse(new)
            if kind in ("compare", "arith", "bool"):
                rep = f"({rep})"
            if kind == "return":
                rep = "return None"
            line = old[:c0] + rep + old[c1:]
            if line == old:
                continue
            src = "".join(lines[:ln - 1]) + line + "".join(lines[ln:])
            try:
                ast.parse(src)
            except SyntaxError:
                continue
            m = Mutant(rel, ln, c0, kind, old.strip(), line.strip(), src)
            if m.ident not in seen:
                seen.add(m.ident)
                out.append(m)
    out.sort(key=lambda m: (m.line, m.col, m.kind, m.mutated))
    return out


def content_hash(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def result_key(file: str, text: str, m: Mutant) -> str:
    """Results-file key: the module's content hash and the mutation (a changed file re-runs)."""
    return f"{file}@{content_hash(text)}|{m.ident}"


def sample(ms: list[Mutant], n: int | None, seed: int, file: str) -> list[Mutant]:
    """A seeded sample of `n` mutants (all when `n` is None), stable for a given file and seed."""
    if n is None or n >= len(ms):
        return list(ms)
    rng = random.Random(f"{seed}:{file}")
    return sorted(rng.sample(ms, n), key=lambda m: (m.line, m.col, m.kind))


def load_equivalents(path: Path = EQUIVALENTS) -> list[dict]:
    """Survivors argued equivalent: entries {file, original, mutated, reason} (lines stripped)."""
    if not path.exists():
        return []
    entries = json.loads(path.read_text())
    for e in entries:
        if not e.get("reason"):
            raise ValueError(f"mutation: equivalent entry {e} in {path} has no `reason`.")
    return entries


def is_equivalent(rec: dict, eqs: list[dict]) -> str | None:
    for e in eqs:
        if (e["file"], e["original"], e["mutated"]) == (rec["file"], rec["original"],
                                                         rec["mutated"]):
            return e["reason"]
    return None


def make_scratch(root: Path = ROOT) -> Path:
    """A scratch copy of the repository (library, tests, benchmarks, config) in a temp dir."""
    dst = Path(tempfile.mkdtemp(prefix="jaxabs-mutation-"))
    ignore = shutil.ignore_patterns("__pycache__", ".git", "results", ".pytest_cache",
                                    ".hypothesis", "*.egg-info")
    for name in ("jaxabs", "tests", "benchmarks"):
        shutil.copytree(root / name, dst / name, ignore=ignore)
    for name in ("pyproject.toml", "README.md"):
        if (root / name).exists():
            shutil.copy2(root / name, dst / name)
    return dst


def run_tests(scratch: Path, tests: list[str], timeout: float) -> tuple[str, float]:
    """Runs `tests` in `scratch` (one process, slow tests excluded): (status, seconds)."""
    cmd = [sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider", "-o", "addopts=",
           "-m", "not slow", *tests]
    env = {**os.environ, "PYTHONPATH": str(scratch), "PYTHONDONTWRITEBYTECODE": "1"}
    t0 = time.monotonic()
    try:
        r = subprocess.run(cmd, cwd=scratch, env=env, timeout=timeout, capture_output=True)
    except subprocess.TimeoutExpired:
        return "timeout", time.monotonic() - t0
    return ("survived" if r.returncode == 0 else "killed"), time.monotonic() - t0


def _sigterm(signum, frame):
    raise KeyboardInterrupt  # `kill PID` stops between writes and removes the scratch copy


def run(files: list[str], *, per_module: int | None, seed: int, results_path: Path,
        timeout: float | None = None, root: Path = ROOT, tests_map: dict | None = None,
        retry_survivors: bool = False, budget_s: float | None = None, log=print) -> dict:
    """Runs the sampled mutants of `files` not yet in `results_path`; returns the results dict.

    `tests_map` (default `TESTS`) maps each file to its test files; `retry_survivors` runs the
    survivors of `files` again (after tests were added), matched by their original and mutated
    line, so a survivor of an earlier version of the module is run on the current one;
    `budget_s` stops starting new mutants after that many seconds (rerun to continue)."""
    tests_map = TESTS if tests_map is None else tests_map
    results = json.loads(results_path.read_text()) if results_path.exists() else {}
    retry: dict[str, set] = {}   # file -> (original, mutated) of its survivors, any content
    if retry_survivors:   # kept in the results until rerun: an interrupted retry loses none
        for r in results.values():
            if r["status"] == "survived" and r["file"] in files:
                retry.setdefault(r["file"], set()).add((r["original"], r["mutated"]))
    t_start = time.monotonic()
    scratch = make_scratch(root)
    baseline: dict[tuple, float] = {}
    try:
        for file in files:
            text = (root / file).read_text()
            todo = [m for m in sample(mutants(file, root), per_module, seed, file)
                    if result_key(file, text, m) not in results]
            if retry.get(file):   # survivors, also outside this sample or of an edited module
                done = {m.ident for m in todo}
                todo += [m for m in mutants(file, root) if m.ident not in done
                         and (m.original, m.mutated) in retry[file]
                         and results.get(result_key(file, text, m), {}).get(
                             "status", "survived") == "survived"]
            if not todo:
                continue
            tests = tests_map[file]
            if tuple(tests) not in baseline:   # unmutated: must pass; its time sets the timeout
                status, baseline[tuple(tests)] = run_tests(scratch, tests, timeout or 1800)
                if status != "survived":
                    raise RuntimeError(f"mutation: the tests of {file} fail unmutated ({tests}).")
            base = baseline[tuple(tests)]
            limit = timeout or max(60.0, 3.0 * base)
            log(f"{file}: {len(todo)} mutants, tests {base:.0f} s, timeout {limit:.0f} s")
            target = scratch / file
            try:
                for m in todo:
                    if budget_s is not None and time.monotonic() - t_start > budget_s:
                        log(f"budget of {budget_s:.0f} s spent: stopping (rerun to continue)")
                        return results
                    target.write_text(m.source)
                    st, sec = run_tests(scratch, tests, limit)
                    results[result_key(file, text, m)] = {
                        "file": file, "line": m.line, "kind": m.kind, "original": m.original,
                        "mutated": m.mutated, "status": st, "seconds": round(sec, 1)}
                    log(f"  {st:8s} {file}:{m.line}  {m.mutated}")
                    results_path.parent.mkdir(parents=True, exist_ok=True)
                    results_path.write_text(json.dumps(results, indent=1, sort_keys=True))
            finally:
                target.write_text(text)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    return results


def summarise(results: dict, files: list[str], root: Path = ROOT,
              eqs: list[dict] | None = None) -> dict:
    """Per-module score over the current content of each file, and the survivors."""
    eqs = load_equivalents() if eqs is None else eqs
    out = {}
    for file in files:
        prefix = f"{file}@{content_hash((root / file).read_text())}|"
        recs = [r for k, r in results.items() if k.startswith(prefix)]
        if not recs:
            continue
        killed = sum(r["status"] in ("killed", "timeout") for r in recs)
        surv, equiv = [], []
        for r in recs:
            if r["status"] == "survived":
                reason = is_equivalent(r, eqs)
                (equiv if reason else surv).append({**r, **({"reason": reason} if reason else {})})
        denom = len(recs) - len(equiv)
        out[file] = {"mutants": len(recs), "killed": killed, "equivalent": len(equiv),
                     "score": killed / denom if denom else 1.0,
                     "survivors": sorted(surv, key=lambda r: r["line"]), "equivalents": equiv}
    return out


def print_table(summary: dict, log=print) -> None:
    log(f"{'module':40s} {'mutants':>7s} {'killed':>6s} {'equiv':>5s} {'score':>6s}")
    for file, s in summary.items():
        log(f"{file:40s} {s['mutants']:7d} {s['killed']:6d} {s['equivalent']:5d} "
            f"{100 * s['score']:5.0f}%")
    for file, s in summary.items():
        for r in s["survivors"]:
            log(f"SURVIVED {file}:{r['line']}: {r['original']}  ->  {r['mutated']}")


def _select(prefixes: list[str] | None) -> list[str]:
    files = list(TESTS)
    if prefixes:
        files = [f for p in prefixes for f in files if f.startswith(p.rstrip("/"))]
        files = list(dict.fromkeys(files))   # in the order of the prefixes, once each
        if not files:
            raise SystemExit(f"mutation: no scoped module matches {prefixes}; scope: {list(TESTS)}")
    return files


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.mutation", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--modules", nargs="*", help="path prefixes of scoped modules (default: all)")
    ap.add_argument("--per-module", type=int, default=None, help="seeded sample size per module")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--timeout", type=float, default=None,
                    help="seconds per mutant (default: max(60, 3 x the unmutated tests' time))")
    ap.add_argument("--results", type=Path, default=ROOT / "results" / "mutation.json")
    ap.add_argument("--summary", type=Path, default=ROOT / "results" / "mutation_summary.json")
    ap.add_argument("--list", action="store_true", help="print the sampled mutants, run nothing")
    ap.add_argument("--report", action="store_true", help="summarise the results file only")
    ap.add_argument("--retry-survivors", action="store_true",
                    help="run the selected modules' survivors again (e.g. after adding tests)")
    ap.add_argument("--budget-minutes", type=float, default=None,
                    help="start no new mutant after this many minutes (rerun to continue)")
    a = ap.parse_args(argv)
    files = _select(a.modules)
    if a.list:
        for f in files:
            for m in sample(mutants(f), a.per_module, a.seed, f):
                print(f"{f}:{m.line} [{m.kind}] {m.original}  ->  {m.mutated}")
        return 0
    if a.report:
        results = json.loads(a.results.read_text()) if a.results.exists() else {}
    else:
        signal.signal(signal.SIGTERM, _sigterm)
        budget = None if a.budget_minutes is None else 60.0 * a.budget_minutes
        try:
            results = run(files, per_module=a.per_module, seed=a.seed, results_path=a.results,
                          timeout=a.timeout, retry_survivors=a.retry_survivors, budget_s=budget)
        except KeyboardInterrupt:
            print("mutation: interrupted; rerun with the same arguments to continue")
            results = json.loads(a.results.read_text()) if a.results.exists() else {}
    summary = summarise(results, files)
    a.summary.parent.mkdir(parents=True, exist_ok=True)
    a.summary.write_text(json.dumps(summary, indent=1))
    print_table(summary)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
