"""pm.induce checkpoints: resuming a search from mid-run reproduces the uninterrupted run."""

import shutil

import jax
import numpy as np
import pytest

from jaxabs import pimachine as pm
from tests.pimachine.test_search import SPEC, _oscillator, _tower


def _same(a, b):
    assert str(a.program) == str(b.program)  # parameters printed exactly (float32)
    assert a.loss == b.loss and a.matched == b.matched and a.iterations == b.iterations
    assert a.history["popped"] == b.history["popped"]
    assert a.history["popped_loss"] == b.history["popped_loss"]
    assert a.evaluations == b.evaluations
    assert [str(s.program) for s in a.best] == [str(s.program) for s in b.best]


@pytest.mark.parametrize("case", ["per_step", "sequence"])
def test_resume_from_a_mid_run_checkpoint_matches_uninterrupted(case, tmp_path):
    if case == "per_step":
        trace, spec, its = _oscillator(-4.0, -0.5), SPEC, 10
    else:
        trace = _tower(np.random.default_rng(0), [2, 3, 1], np.array([-0.05, 1.17]))
        spec, its = pm.Spec(actions={"pick": 2, "place": 2}, mode="sequence"), 30
    key = jax.random.key(3)
    full_dir, resume_dir = tmp_path / "full", tmp_path / "resume"
    straight = pm.induce(trace, spec, key=key, max_iterations=its, checkpoint_dir=str(full_dir),
                         checkpoint_every=1)
    assert straight.iterations >= 3
    ckpts = sorted(full_dir.glob("ckpt_*.msgpack"), key=lambda p: int(p.stem.split("_")[1]))
    assert len(ckpts) >= 2
    resume_dir.mkdir()
    shutil.copy(ckpts[1], resume_dir / ckpts[1].name)  # as if killed after iteration 2
    resumed = pm.induce(trace, spec, key=key, max_iterations=its,
                        checkpoint_dir=str(resume_dir), checkpoint_every=1)
    _same(straight, resumed)
    plain = pm.induce(trace, spec, key=key, max_iterations=its)  # checkpoints change nothing
    _same(straight, plain)


def test_checkpoint_of_another_search_or_corrupt_is_refused(tmp_path):
    trace = _oscillator(-4.0, -0.5)
    pm.induce(trace, SPEC, key=jax.random.key(0), max_iterations=2, checkpoint_dir=str(tmp_path),
              checkpoint_every=1)
    with pytest.raises(ValueError, match="different search"):
        pm.induce(trace, SPEC, key=jax.random.key(1), max_iterations=2,
                  checkpoint_dir=str(tmp_path))
    latest = max(tmp_path.glob("ckpt_*.msgpack"), key=lambda p: int(p.stem.split("_")[1]))
    data = bytearray(latest.read_bytes())
    data[-5] ^= 0xFF
    latest.write_bytes(bytes(data))
    with pytest.raises(ValueError, match=latest.name):
        pm.induce(trace, SPEC, key=jax.random.key(0), max_iterations=2,
                  checkpoint_dir=str(tmp_path))
    with pytest.raises(ValueError, match="checkpoint_every"):
        pm.induce(trace, SPEC, key=jax.random.key(0), checkpoint_every=0)


def test_search_state_steps_and_its_json_resume_like_induce():
    """`SearchState.init` + `step` is `pm.induce`; a state rebuilt from `to_json` mid-run
    steps to the same result; the JSON holds ASTs as text, not a pickle."""
    trace, key = _oscillator(-4.0, -0.5), jax.random.key(3)
    ref = pm.induce(trace, SPEC, key=key, max_iterations=6)
    st = pm.SearchState.init(trace, SPEC, key=key)
    assert st.iteration == 0 and not st.done and len(st.queue) == 1
    st.step().step()
    text = st.to_json()
    assert '"call"' in text and "pickle" not in text
    again = pm.SearchState.from_json(text, trace, SPEC, key=key)
    for s in (st, again):
        while not s.done and s.iteration < 6:
            s.step()
        _same(ref, s.result())
    with pytest.raises(TypeError, match="`search` must be pm.ThesisRules"):
        pm.SearchState.init(trace, SPEC, key=key, search="batched")


def test_induce_takes_the_batched_strategy():
    x = np.linspace(1.0, 2.0, 40)
    tr = pm.Trace({"x": x}, ["y"] * 40, 3.0 * x)
    spec = pm.Spec(actions={"y": 1}, functions=pm.SR_FUNCTIONS)
    cfg = pm.BatchedSearch(fit_points=32, top_k=2)
    a = pm.induce(tr, spec, key=jax.random.key(0), search=cfg, max_iterations=2)
    b = pm.induce_batched(tr, spec, key=jax.random.key(0), config=cfg, max_iterations=2)
    assert a.matched and str(a.program.rounded(3)) == "(y (* 3.0 x))" == str(b.program.rounded(3))


@pytest.mark.parametrize("lm", [False, pytest.param(True, marks=pytest.mark.slow)])
def test_batched_search_resumes_from_a_checkpoint_exactly(lm, tmp_path):
    """The batched search is a `SearchState` too: its checkpoint (frontier, deferred work,
    dedup keys, generator) resumes to the uninterrupted result (LM fits included: slow)."""
    rng = np.random.default_rng(1)
    n = 64 if lm else 32
    x, z = rng.uniform(0.5, 2.0, n), rng.uniform(0.5, 2.0, n)
    tr = pm.Trace({"x": x, "z": z}, ["y"] * n, np.sin(1.3 * x) * z if lm else x * z * z + 3 * x)
    spec = pm.Spec(actions={"y": 1}, functions=pm.SR_FUNCTIONS, e_max=1e-3)
    cfg = pm.BatchedSearch(fit_points=48, top_k=3, max_children=300, max_nonlinear=40,
                           defer_nonlinear=1) if lm else \
        pm.BatchedSearch(fit_points=32, top_k=2, max_children=80, max_nonlinear=0)
    key, its = jax.random.key(2), 4 if lm else 3
    full, part = tmp_path / "full", tmp_path / "part"
    straight = pm.induce(tr, spec, key=key, search=cfg, max_iterations=its,
                         checkpoint_dir=str(full), checkpoint_every=1)
    assert straight.iterations == its and (straight.history["nonlinear_fits"] > 0) == lm
    part.mkdir()
    shutil.copy(full / "ckpt_2.msgpack", part / "ckpt_2.msgpack")
    resumed = pm.induce(tr, spec, key=key, search=cfg, max_iterations=its,
                        checkpoint_dir=str(part), checkpoint_every=1)
    _same(straight, resumed)
    assert resumed.history["candidates"] == straight.history["candidates"]
    st = pm.SearchState.init(tr, spec, key=key, search=cfg).step()
    text = st.to_json()
    assert '"BatchedSearch"' in text and '"frontier"' in text
    with pytest.raises(ValueError, match="of search 'BatchedSearch', expected .* 'ThesisRules'"):
        pm.SearchState.from_json(text, tr, spec, key=key)
    with pytest.raises(ValueError, match="different search"):  # other settings, other search
        pm.induce(tr, spec, key=key, search=pm.BatchedSearch(top_k=5), max_iterations=its,
                  checkpoint_dir=str(part))
