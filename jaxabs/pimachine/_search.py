"""Structure search: A* over program ASTs with gradient-guided expansion (thesis sec. 5.4.3).

The search starts from the empty program. Popping a candidate: if it matches within `e_max`
it is returned; otherwise the leaf with the largest gradient norm (eq. 57) is replaced by
every type-compatible depth-1 subtree (each argument a new parameter or a variable), and in
sequence mode the open end of the `(do ...)` is also a leaf: every action with every
admissible argument is appended (a parameter, a variable, a relation `(f var param)`, or a
relation to an already bound parameter). A node whose best leaf has been expanded goes back
into the queue with its next leaf (partial expansion). All children times restarts are
optimised in one vmapped, jitted call (`_optimise.optimise`) and pushed with priority
f = C(rho) + L(rho) (eq. 56).

Host-side bookkeeping (ASTs, the priority queue) is Python; every numeric step is one jitted
call per expansion, with batch and tape capacities padded to power-of-two buckets so a
search compiles a handful of times.
"""

from __future__ import annotations

import dataclasses
import heapq
import itertools
import math
import time
import warnings

import jax
import jax.numpy as jnp
import numpy as np

from jaxabs.pimachine import _search_ckpt as _ckpt
from jaxabs.pimachine._dsl import Action, Call, Do, Param, Program, Var, expr_dim, iter_nodes
from jaxabs.pimachine._dsl import replace_at as _replace
from jaxabs.pimachine._entry import check_search_args, supported_match
from jaxabs.pimachine._interpreter import EvalConfig, make_trace_arrays
from jaxabs.pimachine._optimise import OptConfig, optimise
from jaxabs.pimachine._tape import Capacity, Tape, bucket, encode, measure
from jaxabs.pimachine._trace import SearchConfig, Spec, Trace

__all__ = ["induce", "InductionResult", "Scored", "SearchState", "ThesisRules"]

_HOLE = "__hole__"


@dataclasses.dataclass(frozen=True)
class Scored:
    """A scored program: `f = complexity + loss` (eq. 56)."""

    program: Program
    loss: float
    complexity: float
    matched: bool
    iteration: int
    cost: float  # complexity + loss_weight * loss


@dataclasses.dataclass
class InductionResult:
    """What `induce` returns.

    Attributes:
      program: the induced program (the first match popped, else the lowest-cost program).
      loss: its loss L (eq. 55).
      iterations: A* iterations (pops) used.
      seconds: wall time of the search, compile included.
      history: per-iteration lists: `iteration`, `popped` (program text), `popped_loss`,
        `best_loss` (lowest loss evaluated so far), `best_cost`, `seconds`, `candidates`.
      best: the `k_best` lowest-cost programs evaluated, as `Scored`, best first.
      matched: whether `program` matches the trace within `e_max`.
      evaluations: candidate optimisations run (children times restarts, before padding).
      compile_seconds: time spent in calls that compiled (first call per bucket).
      e_max: the threshold used.
    """

    program: Program
    loss: float
    iterations: int
    seconds: float
    history: dict
    best: list
    matched: bool = False
    evaluations: int = 0
    compile_seconds: float = 0.0
    e_max: float = 0.0


# ----------------------------------------------------------------------------- AST helpers
def _get(stmts, path):
    node = stmts[path[0]].arg
    for i in path[1:]:
        node = node.args[i]
    return node


def _replace_in(stmts, path, new):
    stmts = list(stmts)
    k = path[0]
    stmts[k] = Action(stmts[k].name, _replace(stmts[k].arg, path[1:], new))
    return stmts


def _make_program(stmts, mode) -> Program:
    if mode == "sequence":
        return Program(Do(tuple(stmts)))
    return Program(stmts[0])


def _structure_key(program: Program) -> str:
    def go(n):
        if isinstance(n, Param):
            return n.name if n.name is not None else "P"
        if isinstance(n, Var):
            return n.name
        if isinstance(n, Call):
            return "(" + " ".join([n.fn, *map(go, n.args)]) + ")"
        raise TypeError(n)
    return " ".join(f"({s.name} {go(s.arg)})" for s in program.statements)


@dataclasses.dataclass
class _Node:
    stmts: list            # list[Action]; a hole is Var(_HOLE)
    scored: Scored | None
    leaves: list           # [(grad_norm, path, dim)] sorted by grad norm, descending
    next_leaf: int = 0
    expanded_append: bool = False
    first_fail: int | None = None  # sequence mode: first statement above e_max


@dataclasses.dataclass
class _Child:
    stmts: list
    new_paths: tuple       # paths whose leaves are new (under the replaced leaf / statement)


class _Problem:
    """The context both strategies share: the trace's variables, the function set, the score
    (eq. 56), the generator of host-side draws and the counters a checkpoint keeps."""

    def __init__(self, trace: Trace, spec: Spec, key):
        self.trace, self.spec, self.mode = trace, spec, spec.mode
        self.var_order = list(trace.variables)
        self.var_dims = trace.var_dims
        self.var_index = {n: i for i, n in enumerate(self.var_order)}
        self.functions = spec.functions
        self.e_max = spec.resolve_e_max(trace)
        self.rng = np.random.default_rng(np.asarray(jax.random.key_data(key)).ravel())
        self.weights = spec.complexity_weights
        self.evaluations = 0
        self.compile_seconds = 0.0

    def capacity(self, needs: np.ndarray) -> Capacity:
        """The bucket for a batch of programs' (K, N, S, P, V) needs (few distinct ones)."""
        return Capacity(self.K, bucket(needs[:, 1].max(), 8), bucket(needs[:, 2].max(), 4),
                        bucket(needs[:, 3].max(), 4), bucket(needs[:, 4].max(), 4), self.W)


class _Context(_Problem):
    """The thesis rules' context: vector dimensions, actions, the device trace arrays."""

    def __init__(self, trace: Trace, spec: Spec, key, config: SearchConfig):
        super().__init__(trace, spec, key)
        self.cfg = cfg = config.resolve(spec.mode)
        self.vars_by_dim: dict[int, list[str]] = {}
        for n in self.var_order:
            self.vars_by_dim.setdefault(self.var_dims[n], []).append(n)
        self.actions = dict(spec.actions)
        self.action_index = {a: i for i, a in enumerate(sorted(self.actions))}
        self.W = max([*self.var_dims.values(), *self.actions.values()])
        if trace.thetas.shape[1] > self.W:
            raise ValueError(f"induce: trace thetas have D={trace.thetas.shape[1]} > the "
                             f"largest action dimension {self.W}.")
        self.dimset = sorted({1, *self.var_dims.values(), *self.actions.values()})
        self.T = trace.length
        self.K = 1 if self.mode == "per_step" else self.T
        self.d_max = spec.resolve_d_max(trace)
        self.tr = make_trace_arrays(trace, mode=self.mode, K=self.K, W=self.W,
                                    var_order=self.var_order,
                                    action_index=self.action_index, d_max=self.d_max,
                                    e_max=self.e_max)
        self.loss_weight = spec.resolve_loss_weight(trace)
        self.snap_steps = int(round(cfg.snap_fraction * cfg.steps))
        self.nonfinite = 0  # candidates dropped because their optimised parameters diverged
        self.batch_size = cfg.batch_size

    # -- proposals ---------------------------------------------------------------------
    def _leaf_kinds(self, dim, bound):
        kinds = [("P", dim)]
        if dim in self.vars_by_dim:
            kinds.append(("V", dim))
        kinds += [("B", dim, p) for p in bound if p.dim == dim]
        return kinds

    def subtrees(self, dim, bound, leaves_too: bool):
        """Depth-1 subtrees (and optionally leaves) of output dimension `dim`."""
        out = []
        if leaves_too:
            out += [(k,) for k in self._leaf_kinds(dim, bound)]
        for fname, fn in self.functions.items():
            for dims in itertools.product(self.dimset, repeat=fn.arity):
                try:
                    if fn.type_rule(dims) != dim:
                        continue
                except ValueError:
                    continue
                kind_lists = [self._leaf_kinds(d, bound) for d in dims]
                for kinds in itertools.product(*kind_lists):
                    if all(k[0] != "V" for k in kinds):
                        continue  # a constant subtree is a parameter
                    if fn.commutative and fn.arity == 2 and _kind_order(kinds[0]) > \
                            _kind_order(kinds[1]):
                        continue
                    out.append((fname, *kinds))
        return out

    def build(self, spec_tuple):
        """A template node for a subtree spec; variables are placeholders filled per restart."""
        def leaf(k):
            if k[0] == "P":
                return Param((0.0,) * k[1])
            if k[0] == "V":
                return Var(self.vars_by_dim[k[1]][0])
            return k[2]
        if len(spec_tuple) == 1:
            return leaf(spec_tuple[0])
        return Call(spec_tuple[0], tuple(leaf(k) for k in spec_tuple[1:]))


def _kind_order(k):
    return (k[0], k[1], k[2].name if len(k) > 2 else "")


def _bound_params(stmts):
    """Parameters that appear as a function argument (relation parameters), by identity."""
    out, seen = [], set()
    for s in stmts:
        for n in list(iter_nodes(s.arg))[1:]:  # function arguments, at any depth
            if isinstance(n, Param):
                key = n.name if n.name is not None else id(n)
                if key not in seen:
                    seen.add(key)
                    out.append(n)
    return out


# ----------------------------------------------------------------------------- the A* core
class _Strategy:
    """What differs between searches: the context `start` builds (with the first open list
    and the strategy's own host data, `memory`) and one iteration, `expand`. The state,
    history, result and checkpoint are shared (`SearchState`)."""

    history_keys: tuple = ()
    counters: tuple = ("evaluations", "compile_seconds")  # context counters a checkpoint keeps

    def validate(self, trace, spec) -> None:
        """Raises for a problem this strategy cannot search (before the common checks)."""

    def done(self, state) -> bool:
        return state.found is not None or not state.queue

    def settings(self, ctx):
        """What a checkpoint's fingerprint holds of the settings (dataclasses)."""
        return ctx.cfg

    def match_count(self, ctx) -> int | None:
        """How many errors the returned loss sums (`supported_match`'s `count`): the thesis
        rules' per-step loss sums one per time step; a sequence loss is only re-checked
        for finiteness (None)."""
        return ctx.trace.length if ctx.mode == "per_step" else None

    def finish(self, state) -> tuple[Scored, list]:
        """`(returned program, best list)` of a finished (or stopped) search."""
        ctx = state.ctx
        if state.found is not None:
            return state.found, list(state.best)
        if not state.best and getattr(ctx, "nonfinite", 0):
            raise RuntimeError(f"induce: all {ctx.nonfinite} candidates diverged to "
                               "non-finite parameters (float32 overflow?); rescale the "
                               "trace's variables and thetas to moderate units.")
        if not state.best:
            raise RuntimeError("induce: no candidate was evaluated (max_seconds too small?).")
        return state.best[0], list(state.best)

    # JSON codecs of the state's parts (defaults: `Scored` best lists, JSON-ready memory)
    best_to_json = staticmethod(_ckpt.enc_scored)
    best_from_json = staticmethod(lambda d: _ckpt.dec_scored(d, Scored))

    def memory_to_json(self, memory):
        return memory

    def memory_from_json(self, doc):
        return doc


def score(ctx, prog: Program, loss: float, matched: bool, iteration: int) -> Scored:
    """`prog` scored with f = C(rho) + w L (eq. 56; `ctx.weights`, `ctx.loss_weight`)."""
    c = prog.complexity(ctx.weights)
    return Scored(prog, loss, c, matched, iteration, c + ctx.loss_weight * loss)


@dataclasses.dataclass(frozen=True)
class ThesisRules(_Strategy):
    """The thesis's expansion (sec. 5.4.3): pop one program, replace its leaf of largest
    gradient norm (eq. 57) by every depth-1 subtree, optimise the children by gradient
    descent (`pm.SearchConfig` sets restarts, steps, ...). The default `search` of
    `pm.induce`; `pm.BatchedSearch` is the other strategy."""

    counters = ("evaluations", "nonfinite", "compile_seconds")

    def start(self, trace, spec, key, config):
        ctx = _Context(trace, spec, key, config)
        roots = [] if ctx.mode == "sequence" else [Action(a, Var(_HOLE)) for a in ctx.actions]
        return ctx, [_Node(stmts=roots, scored=None, leaves=[])], {}

    def expand(self, state, max_seconds, count_compile):
        """Pop one program: a match ends the search, else its children are pushed."""
        ctx = state.ctx
        _, _, node = heapq.heappop(state.queue)
        n_eval = 0
        if node.scored is not None and node.scored.matched:
            found = node.scored
            if ctx.mode == "sequence" and ctx.cfg.abstraction:
                found = _abstract(ctx, node, found, state.iteration, state.best)
            state.found = found
        else:
            children = _expand(ctx, node)
            if children:
                scored_children, n_eval = _evaluate(ctx, children, state.seen, state.iteration)
                for child in scored_children:
                    state.best_loss = min(state.best_loss, child.scored.loss)
                    _keep_best(state.best, child.scored, ctx.cfg.k_best)
                    state.push(child.scored.cost, child)
            if node.scored is not None and node.next_leaf < len(node.leaves):
                state.push(node.scored.cost, node)
        sc = node.scored
        return (str(sc.program) if sc else "<empty>", float(sc.loss) if sc else math.inf,
                n_eval, {})

    @staticmethod
    def node_to_json(n) -> dict:
        return {"stmts": [_ckpt.enc(s) for s in n.stmts], "scored": _ckpt.enc_scored(n.scored),
                "leaves": [[float(g), _ckpt.enc_path(p), int(d)] for g, p, d in n.leaves],
                "next_leaf": n.next_leaf, "expanded_append": n.expanded_append,
                "first_fail": n.first_fail}

    @staticmethod
    def node_from_json(d) -> _Node:
        return _Node(stmts=[_ckpt.dec(s) for s in d["stmts"]],
                     scored=_ckpt.dec_scored(d["scored"], Scored),
                     leaves=[(g, _ckpt.dec_path(p), dim) for g, p, dim in d["leaves"]],
                     next_leaf=d["next_leaf"], expanded_append=d["expanded_append"],
                     first_fail=d["first_fail"])


_HISTORY = ("iteration", "popped", "popped_loss", "best_loss", "best_cost", "seconds",
            "candidates")


@dataclasses.dataclass(eq=False)
class SearchState:
    """A search between two iterations: `SearchState.init(...)`, then `state.step()`.

    One state for every strategy (`pm.ThesisRules`, `pm.BatchedSearch`): the strategy only
    decides how an iteration expands the open list. The state is host data (ASTs and
    numbers), serialised by `to_json` (a checkpoint is this text in a checksummed file);
    what the search compiles or lays out on the device is rebuilt from the trace, spec, key,
    search and config. `step` advances the state it is given by one iteration and returns
    it (its containers are reused, as an optimiser's buffers are donated); equal states step
    to equal states, so a search resumed from `to_json` ends exactly as an uninterrupted one
    (without a `max_seconds` budget, which a step may stop at).

    Attributes:
      iteration: iterations done (thesis rules: pops; batched: pops of `top_k`).
      queue: the open list, a heap of `(f, tie, node)` (f = C + w L, eq. 56).
      counter: the next tie-break number.
      seen: structure key -> what the strategy keeps of it (lowest loss, or whether its
        representative is linear in its parameters).
      best: the `k_best` lowest-cost programs, best first.
      history: per-iteration lists (see `InductionResult`).
      best_loss: lowest loss evaluated.
      found: the matching `Scored` program once one was popped, else None.
      elapsed: seconds spent in `step` (including steps before a resume).
      search: the strategy.
      memory: the strategy's own host data (the batched search's frontier, deferred work).
    """

    iteration: int
    queue: list
    counter: int
    seen: dict
    best: list
    history: dict
    best_loss: float
    found: Scored | None
    elapsed: float
    search: _Strategy
    memory: dict
    ctx: object = dataclasses.field(repr=False)
    started: float = dataclasses.field(repr=False, default=0.0)  # perf_counter of elapsed 0

    @classmethod
    def init(cls, trace: Trace, spec: Spec, *, key: jax.Array, search=None,
             config: SearchConfig | None = None) -> SearchState:
        """The state before the first iteration (the empty program in the open list)."""
        search = _check_search(search, "SearchState.init")
        check_search_args("SearchState.init", trace, spec, key=key, max_iterations=1,
                          config=config)
        config = SearchConfig() if config is None else config
        if not isinstance(config, SearchConfig):
            raise TypeError(f"SearchState.init: `config` must be a pm.SearchConfig, got "
                            f"{type(config).__name__}.")
        t0 = time.perf_counter()  # the clock counts building the context (the fit sample, ...)
        ctx, roots, memory = search.start(trace, spec, key, config)
        history = {k: [] for k in _HISTORY + search.history_keys}
        return cls(0, [(math.inf, i, n) for i, n in enumerate(roots)], len(roots), {}, [],
                   history, math.inf, None, 0.0, search, memory, ctx, t0)

    @property
    def done(self) -> bool:
        """A program matched, or nothing is left to expand."""
        return self.search.done(self)

    def clock(self, count_compile: bool = True) -> float:
        """Seconds since the search started (less compile time unless `count_compile`)."""
        return time.perf_counter() - self.started - (
            0.0 if count_compile else self.ctx.compile_seconds)

    def step(self, *, max_seconds: float | None = None,
             count_compile: bool = True) -> SearchState:
        """One iteration of the strategy (the batched search may stop it at `max_seconds`)."""
        if self.done:
            return self
        t0 = time.perf_counter()
        self.iteration += 1
        popped, popped_loss, n_eval, extra = self.search.expand(self, max_seconds,
                                                                count_compile)
        self.elapsed += time.perf_counter() - t0
        h = self.history
        for k, v in (("iteration", self.iteration), ("popped", popped),
                     ("popped_loss", popped_loss), ("best_loss", float(self.best_loss)),
                     ("best_cost", float(self.best[0].cost) if self.best else math.inf),
                     ("seconds", self.elapsed), ("candidates", n_eval), *extra.items()):
            h[k].append(v)
        return self

    def push(self, cost, node):
        heapq.heappush(self.queue, (cost, self.counter, node))
        self.counter += 1

    def result(self, seconds: float | None = None) -> InductionResult:
        """The `InductionResult`: the match if one was found, else the lowest-cost program."""
        found, best = self.search.finish(self)
        ctx = self.ctx
        return InductionResult(
            program=found.program, loss=float(found.loss), iterations=self.iteration,
            seconds=self.elapsed if seconds is None else seconds, history=self.history,
            best=best, evaluations=ctx.evaluations,
            matched=supported_match(found.matched, found.loss, ctx.e_max,
                                    count=self.search.match_count(ctx)),
            compile_seconds=ctx.compile_seconds, e_max=ctx.e_max)

    def to_json(self) -> str:
        """The state as JSON text (ASTs node by node; never a pickle)."""
        return _ckpt.state_to_json(self)

    @classmethod
    def from_json(cls, text: str, trace: Trace, spec: Spec, *, key: jax.Array, search=None,
                  config: SearchConfig | None = None) -> SearchState:
        """The state `to_json` wrote, for the same trace, spec, key, search and config."""
        state = cls.init(trace, spec, key=key, search=search, config=config)
        state = _ckpt.state_from_json(text, state)
        state.started = time.perf_counter() - state.elapsed
        return state


def _check_search(search, where) -> _Strategy:
    if search is None:
        return ThesisRules()
    if not isinstance(search, _Strategy):
        raise TypeError(f"{where}: `search` must be pm.ThesisRules() or pm.BatchedSearch(...), "
                        f"got {type(search).__name__}.")
    return search


# ----------------------------------------------------------------------------- induce
def induce(trace: Trace, spec: Spec, *, key: jax.Array, search=None,
           config: SearchConfig | None = None, max_iterations: int = 200,
           max_seconds: float | None = None, verbose: bool = False,
           checkpoint_dir: str | None = None, checkpoint_every: int = 10,
           count_compile: bool = True) -> InductionResult:
    """Induces a program explaining `trace` (A* + parameter fits, thesis sec. 5.4).

    Args:
      trace: the observation trace.
      spec: actions, functions, mode and error functions (eq. 55, 58).
      key: PRNG key (parameter initialisation and variable choices of restarts).
      search: the expansion strategy: `pm.ThesisRules()` (the default: the thesis's
        gradient-guided leaf expansion, any mode and dimensions) or `pm.BatchedSearch(...)`
        (top-k frontier expansion with canonical-form dedup and closed-form linear fits; per-
        step scalar laws, see `pm.induce_batched`).
      config: the search's settings (`pm.SearchConfig`; None: the defaults). The batched
        search uses `max_size` and `k_best` and rejects the other fields.
      max_iterations: most iterations (pops; `pm.BatchedSearch` pops `top_k` each).
      max_seconds: optional wall-time limit.
      verbose: print one line per iteration.
      checkpoint_dir: directory of `ckpt_<iteration>.msgpack` search checkpoints (None:
        none), each the serialised `SearchState`. If it holds a checkpoint of the same search
        (same trace, spec, search, config, key and `max_iterations`), the search resumes from
        it and ends exactly as an uninterrupted run would; a checkpoint of another search is
        refused.
      checkpoint_every: iterations between checkpoints.
      count_compile: whether JAX compiles count towards `max_seconds` (and the batched
        search's `found_seconds`; False: search time only, as after a warm-up).

    Returns:
      `InductionResult` (`.program`, `.loss`, `.iterations`, `.seconds`, `.history`, `.best`).

    Example:
      >>> spec = pm.Spec(actions={"accel": 1})
      >>> res = pm.induce(trace, spec, key=jax.random.key(0), max_iterations=50)
      >>> print(res.program)   # (accel (+ (* -4.0 x) (* -0.3 v)))
    """
    search = _check_search(search, "induce")
    checkpoint_dir = check_search_args(
        "induce", trace, spec, key=key, max_iterations=max_iterations,
        max_seconds=max_seconds, verbose=verbose, config=config,
        checkpoint_dir=checkpoint_dir, checkpoint_every=checkpoint_every,
        count_compile=count_compile)
    search.validate(trace, spec)
    unknown = sorted(set(trace.actions) - set(spec.actions))
    if unknown:
        raise ValueError(f"induce: trace actions {unknown} are not in `spec.actions`.")
    unused = sorted(set(spec.actions) - set(trace.actions))
    if unused:
        warnings.warn(f"induce: `spec.actions` {unused} never occur in the trace; a program "
                      "using them cannot match it (they only widen the search).", stacklevel=2)
    state = SearchState.init(trace, spec, key=key, search=search, config=config)
    fp = None
    if checkpoint_dir is not None:
        fp = _ckpt.fingerprint(trace, spec, key, max_iterations, search.settings(state.ctx))
        restored = _ckpt.load_search(checkpoint_dir, fp=fp)
        if restored is not None:
            state = _ckpt.state_from_json(restored, state)
            state.started -= state.elapsed
    while not state.done and state.iteration < max_iterations:
        if max_seconds is not None and state.clock(count_compile) > max_seconds:
            break
        state.step(max_seconds=max_seconds, count_compile=count_compile)
        if verbose:
            h = state.history
            print(f"[pm.induce] it {state.iteration}: {h['candidates'][-1]} candidates, popped "
                  f"{h['popped'][-1]} L={h['popped_loss'][-1]:.4g} best L={state.best_loss:.4g}",
                  flush=True)
        if checkpoint_dir is not None and state.iteration % checkpoint_every == 0 \
                and not state.done:
            _ckpt.save_search(checkpoint_dir, fp=fp, state=state)
    return state.result(seconds=state.clock())


def _keep_best(best: list, s: Scored, k: int):
    key = _structure_key(s.program)
    for i, b in enumerate(best):
        if _structure_key(b.program) == key:
            if s.cost < b.cost:
                best[i] = s
            break
    else:
        best.append(s)
    best.sort(key=lambda b: b.cost)
    del best[k:]


def _expand(ctx: _Context, node: _Node) -> list[_Child]:
    children: list[_Child] = []
    stmts = node.stmts
    bound = _bound_params(stmts) if ctx.cfg.reuse else []
    if node.scored is None and ctx.mode == "per_step":
        # the empty program: the root hole of each action
        for s in stmts:
            for sub in ctx.subtrees(ctx.actions[s.name], [], leaves_too=True):
                new = [Action(s.name, ctx.build(sub))]
                children.append(_Child(new, ((0,),)))
        return children
    if ctx.mode == "per_step" and not node.expanded_append:
        # the open end of a per-step program is above its root: wrap it, (f root new)
        node.expanded_append = True
        for k in range(len(stmts)):
            children += _wrap_root(ctx, stmts, k)
    if ctx.mode == "sequence" and not node.expanded_append and len(stmts) < ctx.T \
            and node.first_fail is None:
        node.expanded_append = True
        k = len(stmts)
        for a in sorted(ctx.actions):
            for sub in ctx.subtrees(ctx.actions[a], bound, leaves_too=True):
                new = list(stmts) + [Action(a, ctx.build(sub))]
                children.append(_Child(new, ((k,),)))
    if node.next_leaf < len(node.leaves):
        _, path, dim = node.leaves[node.next_leaf]
        node.next_leaf += 1
        redundant = _redundant_fn(stmts, path)
        for sub in ctx.subtrees(dim, bound, leaves_too=False):
            if sub[0] == redundant and any(k[0] == "P" for k in sub[1:]):
                continue  # (f p (f q x)) re-parametrises (f p x): skip
            new = _replace_in(stmts, path, ctx.build(sub))
            children.append(_Child(new, (path,)))
    return children


def _wrap_root(ctx: _Context, stmts, k) -> list[_Child]:
    """Children `(f root sub)` / `(f sub root)` of statement k, sub a leaf or depth-1 subtree."""
    root = stmts[k].arg
    d_root = expr_dim(root, ctx.var_dims, ctx.functions)
    target = ctx.actions[stmts[k].name]
    out = []
    for fname, fn in ctx.functions.items():
        if fn.arity != 2:
            continue
        for d_new in ctx.dimset:
            for side in ((0, 1) if not fn.commutative else (0,)):
                dims = (d_root, d_new) if side == 0 else (d_new, d_root)
                try:
                    if fn.type_rule(dims) != target:
                        continue
                except ValueError:
                    continue
                for sub in ctx.subtrees(d_new, [], leaves_too=True):
                    if len(sub) == 1 and sub[0][0] == "P" and fname in ("+", "*") and \
                            isinstance(root, Call) and root.fn == fname and \
                            any(isinstance(a, Param) for a in root.args):
                        continue  # (f p (f q x)) re-parametrises
                    new_node = ctx.build(sub)
                    args = (root, new_node) if side == 0 else (new_node, root)
                    new = list(stmts)
                    new[k] = Action(stmts[k].name, Call(fname, args))
                    out.append(_Child(new, ((k, 1 - side),)))
    return out


def _redundant_fn(stmts, path):
    """The function whose new parameter would be redundant at `path`, if any.

    Replacing a leaf whose parent is an associative-commutative call (`+`, `*`) with a
    parameter sibling by the same call with a new parameter only re-parametrises it.
    """
    if len(path) < 2:
        return None
    parent = _get(stmts, path[:-1])
    if parent.fn not in ("+", "*") or len(parent.args) != 2:
        return None
    sibling = parent.args[1 - path[-1]]
    return parent.fn if isinstance(sibling, Param) else None


def _under(path, prefixes):
    return any(path[:len(p)] == p for p in prefixes)


def _evaluate(ctx: _Context, children: list[_Child], seen: dict, iteration: int):
    """Optimises all children x restarts in one jitted call; returns scored `_Node`s."""
    cfg = ctx.cfg
    uniq, keys = [], set()
    for c in children:
        prog = _make_program(c.stmts, ctx.mode)
        key = _structure_key(prog)
        if key in keys or prog.size > cfg.max_size:
            continue
        keys.add(key)
        uniq.append(c)
    if not uniq:
        return [], 0
    progs = [_make_program(c.stmts, ctx.mode) for c in uniq]
    needs = np.array([measure(p) for p in progs])
    cap = ctx.capacity(needs)
    rows_tape, rows_p, rows_v, rows_new, owner = [], [], [], [], []
    encs = []
    for ci, (c, prog) in enumerate(zip(uniq, progs, strict=False)):
        enc = encode(prog, cap, functions=ctx.functions, var_index=ctx.var_index,
                     var_dims=ctx.var_dims, action_index=ctx.action_index)
        encs.append(enc)
        new_slots = [j for j, paths in enumerate(enc.param_paths)
                     if all(_under(p, c.new_paths) for p in paths)
                     and not any(isinstance(_get(c.stmts, p), Param) and
                                 _get(c.stmts, p).name is not None for p in paths)]
        new_vars = [(kv, path) for kv, path in enc.var_paths if _under(path, c.new_paths)]
        choices = [ctx.vars_by_dim[ctx.var_dims[_get(c.stmts, path).name]]
                   for _, path in new_vars]
        total = int(np.prod([len(ch) for ch in choices])) if choices else 1
        n_rest = max(2, min(cfg.restarts, total)) if choices else 2
        n_rest = min(n_rest, cfg.restarts)
        if total <= n_rest:
            combos = [i % total for i in range(n_rest)]
        else:
            combos = ctx.rng.choice(total, size=n_rest, replace=False).tolist()
        newp = np.zeros((cap.P,), bool)
        newp[new_slots] = True
        for r in range(n_rest):
            vidx = enc.vidx.copy()
            rem = combos[r]
            for (kv, _), ch in zip(new_vars, choices, strict=False):
                vidx[kv] = ctx.var_index[ch[rem % len(ch)]]
                rem //= len(ch)
            params = enc.params.copy()
            for j in new_slots:
                d = enc.tape.pdim[j]
                params[j, :d] = ctx.rng.normal(0.0, 0.1, size=d)
            rows_tape.append(enc.tape)
            rows_p.append(params)
            rows_v.append(vidx)
            rows_new.append(newp)
            owner.append(ci)
    n = len(owner)
    res = _run_batched(ctx, cap, rows_tape, rows_p, rows_v, rows_new)
    ctx.evaluations += n
    # best restart per child
    owner = np.array(owner)
    loss = np.where(np.isfinite(res.loss[:n]), res.loss[:n], np.inf)
    out = []
    for ci, (c, enc) in enumerate(zip(uniq, encs, strict=False)):
        rows = np.nonzero(owner == ci)[0]
        r = rows[np.argmin(loss[rows])]
        if not np.all(np.isfinite(res.params[r])):
            ctx.nonfinite += 1  # every restart diverged (overflow): not a program, drop it
            continue
        stmts = _decode(c.stmts, enc, res.params[r], res.vidx[r], ctx.var_order)
        prog = _make_program(stmts, ctx.mode)
        sc = score(ctx, prog, float(loss[r]), bool(res.matched[r]), iteration)
        leaves = []
        for j, paths in enumerate(enc.param_paths):
            if len(paths) == 1 and _get(stmts, paths[0]).name is None:
                leaves.append((float(res.gnorm_p[r, j]), paths[0], int(enc.tape.pdim[j])))
        for (k, v), path in enc.var_paths:
            leaves.append((float(res.gnorm_v[r, k, v]), path, int(enc.tape.vdim[k, v])))
        first_fail = None
        if ctx.mode == "sequence":
            fails = np.nonzero((res.err[r, :len(stmts), 0] > ctx.e_max)
                               & (np.arange(len(stmts)) < ctx.T))[0]
            if len(fails):
                first_fail = int(fails[0])
                # only the failing statement can be repaired; later ones never execute
                leaves = [lf for lf in leaves if lf[1][0] == first_fail]
            else:
                leaves = []  # every statement matches: grow the sequence instead
        leaves.sort(key=lambda x: -x[0])
        key = _structure_key(prog)
        if key in seen and seen[key] <= sc.loss:
            continue  # the same structure was already queued with a lower loss
        seen[key] = sc.loss
        out.append(_Node(stmts, sc, leaves, first_fail=first_fail))
    return out, n


_GLOBAL_CAPS: set = set()


def _run_batched(ctx: _Context, cap: Capacity, rows_tape, rows_p, rows_v, rows_new):
    """Runs the optimiser over rows in chunks of the fixed batch size (padded)."""
    spec = ctx.spec
    n = len(rows_p)
    B = ctx.batch_size
    n_pad = -(-n // B) * B
    idx = list(range(n)) + [0] * (n_pad - n)
    tape = Tape(*[np.stack([getattr(rows_tape[i], f) for i in idx]) for f in Tape._fields])
    params = np.stack([rows_p[i] for i in idx])
    vidx = np.stack([rows_v[i] for i in idx])
    newp = np.stack([rows_new[i] for i in idx])
    cfg = OptConfig(EvalConfig(ctx.functions, cap.S, ctx.mode, spec.action_error,
                               spec.resolved_length_error),
                    steps=ctx.cfg.steps, learning_rate=ctx.cfg.learning_rate,
                    inherited_lr=ctx.cfg.inherited_lr, snap_steps=ctx.snap_steps)
    outs = []
    for c in range(n_pad // B):
        sl = slice(c * B, (c + 1) * B)
        cache_key = (cap, B, cfg, ctx.tr.mem.shape)
        t0 = time.perf_counter()
        res = optimise(Tape(*[jnp.asarray(x[sl]) for x in tape]), jnp.asarray(params[sl]),
                       jnp.asarray(vidx[sl]), jnp.asarray(newp[sl]), ctx.tr, cfg)
        res = jax.tree_util.tree_map(np.asarray, res)
        if cache_key not in _GLOBAL_CAPS:
            ctx.compile_seconds += time.perf_counter() - t0
            _GLOBAL_CAPS.add(cache_key)
        outs.append(res)
    return jax.tree_util.tree_map(lambda *xs: np.concatenate(xs)[:n], *outs)


def _decode(stmts, enc, params, vidx, var_order):
    """Substitutes optimised parameter values and snapped variables into the ASTs."""
    new_leaf = {}
    named = {}
    for j, paths in enumerate(enc.param_paths):
        d = int(enc.tape.pdim[j])
        for p in paths:
            old = _get(stmts, p)
            node = Param(tuple(float(x) for x in params[j, :d]), old.name)
            if old.name is not None:
                named[old.name] = node
            new_leaf[p] = node
    for (k, v), path in enc.var_paths:
        new_leaf[path] = Var(var_order[int(vidx[k, v])])
    out = list(stmts)
    for path, node in new_leaf.items():
        out = _replace_in(out, path, node)
    return out


# ----------------------------------------------------------------------------- abstraction
def _abstract(ctx: _Context, node: _Node, scored: Scored, iteration: int, best: list):
    """Sequence mode: relate all absolute parameters of one action to one shared parameter.

    For each action whose statements take a bare parameter (an absolute location) in two or
    more places, propose `(+ v_k q)` in all of them with one new shared parameter `q`
    (initialised, per restart, relative to each compatible variable at the first such step;
    the variable leaves start at the nearest variable and are snapped by the optimiser).
    A proposal replaces the match if it still matches at lower cost f.
    """
    if "+" not in ctx.functions:
        return scored
    stmts = node.stmts
    mem = np.asarray(ctx.tr.mem)[:, :, 0]                         # [K, M, W]
    best_sc = scored
    for a in sorted(ctx.actions):
        ks = [k for k, s in enumerate(stmts) if s.name == a and isinstance(s.arg, Param)
              and s.arg.name is None]
        d = ctx.actions[a]
        if len(ks) < 2 or d not in ctx.vars_by_dim:
            continue
        cands = ctx.vars_by_dim[d]
        name = f"p{sum(1 for _ in _bound_params(stmts))}"
        rows = []
        for u in cands:
            k0 = ks[0]
            q = np.asarray(stmts[k0].arg.value) - mem[k0, ctx.var_index[u], :d]
            qp = Param(tuple(q.tolist()), name)
            new = list(stmts)
            for k in ks:
                target = np.asarray(stmts[k].arg.value) - q
                dist = [np.sum((mem[k, ctx.var_index[c], :d] - target) ** 2) for c in cands]
                new[k] = Action(a, Call("+", (Var(cands[int(np.argmin(dist))]), qp)))
            rows.append(new)
        children = [_Child(r, ()) for r in rows]
        scored_children, _ = _evaluate_keep_values(ctx, children, iteration)
        for ch in scored_children:
            _keep_best(best, ch.scored, ctx.cfg.k_best)
            if ch.scored.matched and ch.scored.cost < best_sc.cost:
                best_sc = ch.scored
        if best_sc is not scored:
            stmts = [s for s in best_sc.program.statements]
            scored = best_sc
    return best_sc


def _evaluate_keep_values(ctx: _Context, children: list[_Child], iteration: int):
    """Optimises children from their current values (no random re-initialisation)."""
    progs = [_make_program(c.stmts, ctx.mode) for c in children]
    needs = np.array([measure(p) for p in progs])
    cap = ctx.capacity(needs)
    encs = [encode(p, cap, functions=ctx.functions, var_index=ctx.var_index,
                   var_dims=ctx.var_dims, action_index=ctx.action_index) for p in progs]
    n = len(encs)
    newp = [np.zeros((cap.P,), bool) for _ in range(n)]  # initialised from the match
    res = _run_batched(ctx, cap, [e.tape for e in encs], [e.params for e in encs],
                       [e.vidx for e in encs], newp)
    ctx.evaluations += n
    out = []
    for i in range(n):
        stmts = _decode(children[i].stmts, encs[i], res.params[i], res.vidx[i], ctx.var_order)
        prog = _make_program(stmts, ctx.mode)
        sc = score(ctx, prog, float(res.loss[i]), bool(res.matched[i]), iteration)
        out.append(_Node(stmts, sc, []))
    return out, n
