"""Checkpoints of a running `pm.induce` search: the A* frontier, not a pickle.

The search state lives on the host (a priority queue of partial programs, the set of
structures seen, the k best programs, the history and the numpy generator that draws
restarts), so it is written as JSON inside a checksummed `jaxabs.save_checkpoint` file:
every AST is encoded node by node (float32 parameter values are exact in JSON), and a
fingerprint of the trace, the spec and the key guards against resuming a different search.

Resuming from the checkpoint of iteration i and running on reproduces the uninterrupted
search exactly (same pops, same programs, same parameters): the generator state is
restored, and every candidate optimisation is a deterministic function of its inputs.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path
from typing import Any

import jax
import numpy as np

from jaxabs._checkpoint import latest_checkpoint, read_checkpoint_meta, save_checkpoint
from jaxabs._validate import FingerprintError, _bounded
from jaxabs._validate import fingerprint as content_fingerprint
from jaxabs.pimachine._dsl import Action, Call, Do, Param, Program, Var
from jaxabs.pimachine._functions import FunctionSet
from jaxabs.pimachine._trace import Spec, Trace

__all__ = ["dec", "dec_path", "dec_scored", "enc", "enc_path", "enc_scored", "fingerprint",
           "load_search", "save_search", "state_from_json", "state_to_json"]

_FORMAT = "jaxabs.pimachine.search/2"


def _json_default(x):
    if isinstance(x, np.generic):
        return x.item()
    raise TypeError(f"save_search: cannot write {type(x).__name__} to JSON.")


def enc(node) -> list:
    if isinstance(node, Var):
        return ["var", node.name]
    if isinstance(node, Param):
        return ["param", list(node.value), node.name]
    if isinstance(node, Call):
        return ["call", node.fn, [enc(a) for a in node.args]]
    if isinstance(node, Action):
        return ["action", node.name, enc(node.arg)]
    if isinstance(node, Do):
        return ["do", [enc(a) for a in node.body]]
    raise TypeError(f"save_search: cannot encode {type(node).__name__}.")


def dec(obj):
    tag = obj[0]
    if tag == "var":
        return Var(obj[1])
    if tag == "param":
        return Param(tuple(obj[1]), obj[2])
    if tag == "call":
        return Call(obj[1], tuple(dec(a) for a in obj[2]))
    if tag == "action":
        return Action(obj[1], dec(obj[2]))
    if tag == "do":
        return Do(tuple(dec(a) for a in obj[1]))
    raise ValueError(f"load_search: unknown node tag {tag!r} in the checkpoint.")


def enc_scored(s) -> dict | None:
    if s is None:
        return None
    d = {f.name: getattr(s, f.name) for f in dataclasses.fields(s)}
    d["program"] = enc(s.program.root)
    return d


def dec_scored(d, scored_cls):
    if d is None:
        return None
    d = dict(d)
    d["program"] = Program(dec(d["program"]))
    return scored_cls(**d)


def enc_path(path):
    return [enc_path(p) if isinstance(p, tuple) else p for p in path]


def dec_path(path):
    return tuple(dec_path(p) if isinstance(p, list) else p for p in path)


def _describe_spec_value(v) -> Any:
    if isinstance(v, FunctionSet):
        return [[f.name, f.arity, _describe_spec_value(f.impl)] for f in v.values()]
    if callable(v):
        try:
            return content_fingerprint(v, where="induce")
        except FingerprintError as e:
            raise ValueError(f"induce: `checkpoint_dir` cannot be used: {_bounded(str(e))} "
                             "A callable in the search (a function of the set, an action or "
                             "length error) must be fingerprinted by content so that a "
                             "checkpoint of another search is never resumed; pass "
                             "checkpoint_dir=None or use plain Python functions.") from None
    if isinstance(v, dict):
        return {str(k): _describe_spec_value(x) for k, x in sorted(v.items())}
    if isinstance(v, (tuple, list)):
        return [_describe_spec_value(x) for x in v]
    return v


def fingerprint(trace: Trace, spec: Spec, key: jax.Array, max_iterations: int,
                config=None) -> str:
    """A sha256 of everything that determines the search (trace data, spec, config, key)."""
    h = hashlib.sha256()
    for name in sorted(trace.variables):
        h.update(name.encode())
        h.update(np.ascontiguousarray(np.asarray(trace.variables[name], np.float32)).tobytes())
    h.update(json.dumps(list(trace.actions)).encode())
    h.update(np.ascontiguousarray(np.asarray(trace.thetas, np.float32)).tobytes())
    spec_desc = {f.name: _describe_spec_value(getattr(spec, f.name))
                 for f in dataclasses.fields(spec)}
    if config is not None:  # a settings dataclass, or a tuple of them
        spec_desc["config"] = [dataclasses.asdict(c) for c in config] \
            if isinstance(config, tuple) else dataclasses.asdict(config)
    h.update(json.dumps(spec_desc, sort_keys=True, default=str).encode())
    h.update(np.asarray(jax.random.key_data(key)).tobytes())
    h.update(str(int(max_iterations)).encode())
    return h.hexdigest()


def state_to_json(state) -> str:
    """A `SearchState` as JSON text (with the context's generator state and counters)."""
    ctx, search = state.ctx, state.search
    doc = {
        "format": _FORMAT, "search": type(search).__name__, "iterations": state.iteration,
        "elapsed": state.elapsed, "counter": state.counter, "seen": state.seen,
        "queue": [[c, i, search.node_to_json(n)] for c, i, n in state.queue],
        "best": [search.best_to_json(s) for s in state.best], "history": state.history,
        "best_loss": state.best_loss, "found": enc_scored(state.found),
        "rng": ctx.rng.bit_generator.state, "memory": search.memory_to_json(state.memory),
        "counters": {k: getattr(ctx, k) for k in search.counters},
    }
    return json.dumps(doc, allow_nan=True, default=_json_default)


def state_from_json(text: str, state):
    """Fills a fresh `SearchState` (from `SearchState.init`) with the state in `text`."""
    from jaxabs.pimachine._search import Scored
    doc = json.loads(text)
    search = state.search
    if doc.get("format") != _FORMAT or doc.get("search") != type(search).__name__:
        raise ValueError(f"SearchState: the text has format {doc.get('format')!r} of search "
                         f"{doc.get('search')!r}, expected {_FORMAT!r} of "
                         f"{type(search).__name__!r}.")
    ctx = state.ctx
    ctx.rng.bit_generator.state = doc["rng"]
    for k, v in doc["counters"].items():
        setattr(ctx, k, v)
    state.iteration, state.elapsed = doc["iterations"], doc["elapsed"]
    state.queue = [(c, i, search.node_from_json(n)) for c, i, n in doc["queue"]]
    state.counter, state.seen, state.history = doc["counter"], doc["seen"], doc["history"]
    state.best = [search.best_from_json(s) for s in doc["best"]]
    state.best_loss = doc["best_loss"]
    state.found = dec_scored(doc["found"], Scored)
    state.memory = search.memory_from_json(doc["memory"])
    return state


def save_search(directory: str | Path, *, fp: str, state) -> Path:
    """Writes `directory/ckpt_<iteration>.msgpack` (the serialised state) atomically."""
    path = Path(directory) / f"ckpt_{state.iteration}.msgpack"
    save_checkpoint(path, {}, step=state.iteration,
                    meta={"fingerprint": fp, "search": state_to_json(state)})
    return path


def load_search(directory: str | Path, *, fp: str) -> str | None:
    """The serialised state of the newest checkpoint in `directory`; `None` if there is none.

    Raises:
      ValueError: the checkpoint belongs to another search (trace, spec, config, key or
        `max_iterations` differ), or is corrupt (checksum; from `jaxabs.read_checkpoint_meta`).
    """
    latest = latest_checkpoint(directory)
    if latest is None:
        return None
    _, meta = read_checkpoint_meta(latest)
    if meta.get("fingerprint") != fp:
        raise ValueError(f"induce: `checkpoint_dir` {str(directory)!r} holds {latest.name} of a "
                         "different search (trace, spec, config, key or max_iterations "
                         "differ); use another directory or delete it.")
    return meta["search"]
