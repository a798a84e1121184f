"""`loop.run`: demonstrations -> program (pi-machine) -> perceptor trained through it.

With the true symbols in the demonstrations (and `LoopConfig.true_symbols`), `run` is
pieces (a) + (b): induce the program on the true symbols, compile it with `pm.to_jax`, and
train a perceptor through it with `pc.train` (perceptor gradients on the task's reward).

Without them it is the joint loop (c), from observations and the expert's actions only:
start from the autoencoder-pretrained perceptor, then each round (1) perceives the
demonstrations' symbols with the current perceptor, (2) induces a program on them, (3)
trains the perceptor through that program (`loop.train_perceptor`: reward and/or agreement
with the expert). `history` records each round: the program, its fit on the perceived
symbols, the greedy return before and after the round's training, and the env steps used.

References: thesis ch. 4 (perceptor gradients), ch. 5 (the pi-machine), sec. 6.2.2.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxabs import _validate as _v
from jaxabs import perceptor as pc
from jaxabs import pimachine as pm
from jaxabs.loop._demos import check_demonstrations, flatten
from jaxabs.loop._induce import default_variables, induce, linear_law, to_trace
from jaxabs.loop._train import (
    PerceptorConfig,
    evaluate,
    evaluator,
    perceive_all,
    pretrain,
    train_perceptor,
)

__all__ = ["LoopConfig", "LoopResult", "run", "relative_error"]


@dataclasses.dataclass(frozen=True)
class LoopConfig:
    """Settings of `loop.run`.

    Attributes:
      rounds: rounds of the joint loop (c) (perceive, induce, train).
      perceptor: the `loop.PerceptorConfig` (its `train.iterations` are per round; in
        (a)+(b), `rounds * train.iterations` iterations of `pc.train`).
      true_symbols: with `demonstrations["symbols"]`, run (a)+(b) on them (False: the joint
        loop from observations, ignoring them).
      variables: names of the true symbols' columns (default `s0 ...`); perceived symbols are
        `z0 ...`.
      search: the induction's search (None: `loop.default_search()`).
      induce_iterations, induce_seconds, induce_steps: the search's limits and the most
        demonstration steps it reads (evenly subsampled).
      eval_episodes: greedy episodes of each round's evaluation.
      standardize: the joint loop induces on the perceived symbols standardised over the
        demonstrations (`z_i <- (z_i - mean_i) / std_i`, recomputed each round), so the
        program's constants are O(1) whatever the perceptor's scale; `program_fn` applies
        the same map first (its `shift` and `scale` attributes).
      linear_fallback: in the joint loop, when the least-squares affine law over every
        perceived symbol (`loop.linear_law`, a program of the same `+`/`*` DSL) fits the
        expert clearly better (error < 0.9x) than the search's best, that law is the round's
        program (`history[r]["source"]`): the search, limited to a few iterations on noisy
        symbols, can return a constant, which nothing can be trained through. A round also
        keeps the last round's program where it fits the newly perceived symbols better
        (the perceptor was just trained to agree through it).
    """

    rounds: int = 3
    perceptor: PerceptorConfig = PerceptorConfig()
    true_symbols: bool = True
    variables: tuple[str, ...] | None = None
    search: Any = None
    induce_iterations: int = 30
    induce_seconds: float = 60.0
    induce_steps: int = 2000
    eval_episodes: int = 100
    standardize: bool = True
    linear_fallback: bool = True

    def __post_init__(self):
        w = "loop.LoopConfig"
        for name, lo in (("rounds", 1), ("induce_iterations", 1), ("induce_steps", 2),
                         ("eval_episodes", 1)):
            object.__setattr__(self, name, _v.check_int(w, name, getattr(self, name), min=lo))
        object.__setattr__(self, "induce_seconds", _v.check_float(
            w, "induce_seconds", self.induce_seconds, min=0.0, min_open=True))
        if not isinstance(self.perceptor, PerceptorConfig):
            _v.fail(w, "perceptor", "a loop.PerceptorConfig", self.perceptor, exc=TypeError)
        _v.check_bool(w, "true_symbols", self.true_symbols)
        _v.check_bool(w, "standardize", self.standardize)
        _v.check_bool(w, "linear_fallback", self.linear_fallback)
        if self.variables is not None:
            object.__setattr__(self, "variables", tuple(_v.check_names(
                w, "variables", self.variables)))


@dataclasses.dataclass(frozen=True)
class LoopResult:
    """What `loop.run` returns.

    Attributes:
      program: the last induced `pm.Program`.
      program_fn: it as a JAX program of the perceptor's symbols (`pm.to_jax`; in the joint
        loop with `standardize`, after the round's standardisation of the symbols).
      variables: the symbol column names the program reads.
      state: the perceptor's `pc.PerceptorState`.
      history: one dict per round (`round`, `program`, `fit_error`, `return_before`,
        `return_after`, `agreement`, `env_steps`, `train_curve`...).
    """

    program: pm.Program
    program_fn: Callable
    variables: tuple[str, ...]
    state: pc.PerceptorState
    history: list[dict]


def relative_error(program_fn: Callable, symbols, actions) -> float:
    """`sqrt(mean ||rho(s) - a||^2 / mean ||a - mean a||^2)`: 0 is the expert exactly, 1 is
    no better than the mean action."""
    s = np.asarray(symbols, np.float32).reshape(-1, np.shape(symbols)[-1])
    a = np.asarray(actions, np.float32).reshape(len(s), -1)
    pred = np.asarray(program_fn(s)).reshape(a.shape)
    var = max(float(np.sum(np.var(a, 0))), 1e-12)
    return float(np.sqrt(np.mean(np.sum((pred - a) ** 2, -1)) / var))


def _moments(z, mask):
    """Per-column mean and std (floored) of the perceived symbols over the valid steps."""
    valid = z.reshape(-1, z.shape[-1])[mask.reshape(-1) > 0]
    return (valid.mean(0).astype(np.float32),
            np.maximum(valid.std(0), 1e-6).astype(np.float32))


def _standardized(program_fn, shift, scale):
    """`symbols -> program_fn((symbols - shift) / scale)`: the program on the perceptor's own
    symbols (a pure JAX function; the agreement gradient flows through it)."""
    shift, scale = jnp.asarray(shift, jnp.float32), jnp.asarray(scale, jnp.float32)

    def fn(symbols):
        s = jnp.asarray(symbols, jnp.float32)
        return program_fn((s - jnp.broadcast_to(shift, s.shape)) / jnp.broadcast_to(scale, s.shape))

    fn.program, fn.variables, fn.name = program_fn.program, program_fn.variables, program_fn.name
    fn.shift, fn.scale = shift, scale
    return fn


def _induce(demos, spec, key, config: LoopConfig, variables, symbols=None, fallback=False):
    """The induced program, its JAX form, its fit error and where it came from."""
    res = induce(demos, spec, key=key, variables=variables, symbols=symbols,
                 search=config.search, max_iterations=config.induce_iterations,
                 max_seconds=config.induce_seconds, max_steps=config.induce_steps)
    sym = demos["symbols"] if symbols is None else symbols
    flat = flatten({"symbols": sym, "actions": demos["actions"], "mask": demos["mask"]})
    program, source = res.program, "search"
    fn = pm.to_jax(program, list(variables), functions=spec.functions)
    fit = relative_error(fn, flat["symbols"], flat["actions"])
    if fallback and "+" in spec.functions and "*" in spec.functions:
        lin = linear_law(to_trace(demos, spec, variables=variables, symbols=sym,
                                  max_steps=config.induce_steps))
        lin_fn = pm.to_jax(lin, list(variables), functions=spec.functions)
        lin_fit = relative_error(lin_fn, flat["symbols"], flat["actions"])
        if lin_fit < 0.9 * fit:  # clearly better than the search's best
            program, fn, fit, source = lin, lin_fn, lin_fit, "linear fallback"
    return res, program, fn, fit, source


def run(env, demonstrations, spec: pm.Spec, *, symbols, key: jax.Array,
        config: LoopConfig = LoopConfig()) -> LoopResult:
    """Demonstrations -> program -> perceptor (pieces (a)+(b), or the joint loop (c)).

    Args:
      env: Brax-protocol env the perceptor acts in through the program.
      demonstrations: `{"observations" [D, T, *O], "actions" [D, T, ...]}`, plus `symbols
        [D, T, d]` where the user has them and an optional `mask [D, T]`
        (`loop.collect` records them from an expert).
      spec: the per-step `pm.Spec` with the expert's one action and the DSL (e.g.
        `pm.Spec(actions={"force": 1}, functions=loop.LINEAR)`).
      symbols: the perceptor's `pc.GaussianSymbols(d)` (d = the true symbols' width in
        (a)+(b)).
      key: PRNG key.
      config: `loop.LoopConfig`.

    Returns:
      A `LoopResult`.

    Example:
      >>> demos = loop.collect(env, pc.programs.lqr_force_jax(), key=k0, num=10, length=200)
      >>> res = loop.run(env, demos, spec, symbols=pc.GaussianSymbols(4), key=k1)
      >>> print(res.program); res.history[-1]["return_after"]
    """
    w = "loop.run"
    if not isinstance(config, LoopConfig):
        _v.fail(w, "config", "a loop.LoopConfig", config, exc=TypeError)
    if not isinstance(symbols, pc.GaussianSymbols):
        _v.fail(w, "symbols", "a pc.GaussianSymbols(d)", symbols, exc=TypeError)
    if not isinstance(spec, pm.Spec):
        _v.fail(w, "spec", "a pm.Spec", spec, exc=TypeError)
    _v.check_key(w, "key", key)
    demos = check_demonstrations(w, demonstrations)
    cfg = config.perceptor
    horizon = cfg.train.episode_length
    k_ind, k_train, k_eval, k_loop = jax.random.split(key, 4)
    if config.true_symbols and "symbols" in demos:
        d = demos["symbols"].shape[-1]
        if d != symbols.dim:
            _v.fail(w, "symbols", f"a pc.GaussianSymbols({d}) (the demonstrations' symbols "
                    f"have {d} columns)", symbols)
        names = config.variables or default_variables(d, "s")
        res, program, fn, fit, _ = _induce(demos, spec, k_ind, config, names)
        tcfg = dataclasses.replace(cfg.train, iterations=cfg.train.iterations * config.rounds)
        state, hist = pc.train(env, fn, symbols=symbols, key=k_train, config=tcfg)
        ret = evaluate(env, fn, state, key=k_eval, num_episodes=config.eval_episodes,
                       episode_length=horizon)
        row = {"round": 0, "program": str(program), "fit_error": fit,
               "induce_seconds": float(res.seconds), "return_before": None,
               "return_after": float(ret.mean()), "agreement": None,
               "env_steps": float(hist["env_steps"][-1]) if len(hist["env_steps"]) else 0.0,
               "train_curve": np.asarray(hist["mean_return"])}
        return LoopResult(program, fn, tuple(names), state, [row])

    # (c) the joint loop from observations only
    names = default_variables(symbols.dim, "z")
    state = pretrain(env, demos, symbols=symbols, key=k_train, config=cfg)
    history, steps = [], 0.0
    program = fn = prev = None
    for r, k in enumerate(jax.random.split(k_loop, config.rounds)):
        k_i, k_t, k_e0, k_e1 = jax.random.split(k, 4)
        z = perceive_all(state, demos["observations"])
        shift, scale = _moments(z, demos["mask"]) if config.standardize else (0.0, 1.0)
        res, program, prog_fn, fit, source = _induce(
            demos, spec, k_i, config, names, symbols=(z - shift) / scale,
            fallback=config.linear_fallback)
        fn = _standardized(prog_fn, shift, scale)
        if prev is not None:  # keep the last round's program where it still fits better
            flat = flatten({"symbols": z, "actions": demos["actions"], "mask": demos["mask"]})
            prev_fit = relative_error(prev[1], flat["symbols"], flat["actions"])
            if prev_fit < fit:
                program, fn, fit, source = prev[0], prev[1], prev_fit, "kept from last round"
        prev = (program, fn)
        roll = evaluator(env, fn, state.network, state.symbols, config.eval_episodes, horizon)
        before = np.asarray(roll(state.params, k_e0))
        state, hist = train_perceptor(env, fn, demos, state=state, key=k_t, config=cfg)
        after = np.asarray(roll(state.params, k_e1))
        steps += float(hist["env_steps"][-1]) if len(hist["env_steps"]) else 0.0
        history.append({"round": r, "program": str(program.rounded(4)), "fit_error": fit,
                        "source": source,
                        "induce_seconds": float(res.seconds),
                        "return_before": float(before.mean()),
                        "return_after": float(after.mean()),
                        "agreement": float(np.concatenate([hist["agreement_curve"],
                                                           hist["agreement"]])[-1]),
                        "env_steps": steps,
                        "train_curve": np.asarray(hist["mean_return"]),
                        "agreement_curve": hist["agreement_curve"],
                        "mixed_agreement": hist["agreement"]})
    return LoopResult(program, fn, names, state, history)
