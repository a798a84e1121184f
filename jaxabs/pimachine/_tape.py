"""Fixed-capacity postfix tapes: how structurally different programs share one `vmap`.

A program with K statements compiles to, per statement, a postfix tape of N instructions
(opcode, argument index, stack position, output dimension, argument dimensions), padded with
no-ops to a bucketed capacity. Parameters live in one table `[P, W]` shared by all statements
(so `let`-bound parameters are one slot); variable leaves are numbered per statement and read
through a `[K, V]` table of memory-variable indices. Letters: B candidates, K statements,
N tape length, S stack depth, P parameter slots, V variable leaves per statement, W padded
vector width.

Opcodes: 0 no-op, 1 push variable leaf `args`, 2 push parameter slot `args`, 3 + i the i-th
function of the compiled function table.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import NamedTuple

import numpy as np

from jaxabs.pimachine._dsl import Call, Param, Program, Var
from jaxabs.pimachine._functions import as_function_set

__all__ = ["Tape", "Capacity", "Encoded", "encode", "stack_encoded", "bucket", "OP_PAD",
           "OP_VAR", "OP_PARAM", "OP_FN0"]

OP_PAD, OP_VAR, OP_PARAM, OP_FN0 = 0, 1, 2, 3


class Tape(NamedTuple):
    """One candidate's encoding (a leading B axis when batched)."""

    ops: np.ndarray    # [K, N] int32 opcode
    args: np.ndarray   # [K, N] int32 variable-leaf / parameter-slot index
    pos: np.ndarray    # [K, N] int32 stack position written (and first argument read)
    dims: np.ndarray   # [K, N] int32 output dimension
    adims: np.ndarray  # [K, N, 2] int32 argument dimensions (functions)
    act: np.ndarray    # [K] int32 action id, -1 for an empty statement slot
    vdim: np.ndarray   # [K, V] int32 dimension of each variable leaf, 0 if unused
    pdim: np.ndarray   # [P] int32 dimension of each parameter slot, 0 if unused


@dataclasses.dataclass(frozen=True)
class Capacity:
    """Static sizes of a tape bucket (each distinct Capacity compiles once)."""

    K: int
    N: int
    S: int
    P: int
    V: int
    W: int


class Encoded(NamedTuple):
    """A program's tape, initial values and leaf bookkeeping (host side)."""

    tape: Tape
    params: np.ndarray          # [P, W] float32
    vidx: np.ndarray            # [K, V] int32 memory-variable index of each variable leaf
    param_paths: list           # slot -> list of AST paths using it
    var_paths: list             # (statement, leaf) -> AST path, in slot order
    needs: tuple[int, int, int, int, int]  # (K, N, S, P, V) actually used


def bucket(n: int, minimum: int = 1) -> int:
    """The next power of two >= max(n, minimum)."""
    n = max(int(n), int(minimum), 1)
    return 1 << (n - 1).bit_length()


def _postfix(node, path, out):
    if isinstance(node, Call):
        for i, a in enumerate(node.args):
            _postfix(a, path + (i,), out)
    out.append((node, path))


def measure(program: Program) -> tuple[int, int, int, int, int]:
    """(K, N, S, P, V) a program needs."""
    k = len(program.statements)
    n = s = v = 0
    for stmt in program.statements:
        seq: list = []
        _postfix(stmt.arg, (), seq)
        n = max(n, len(seq))
        sp = depth = nv = 0
        for node, _ in seq:
            if isinstance(node, Call):
                sp -= len(node.args) - 1
            else:
                sp += 1
                nv += isinstance(node, Var)
            depth = max(depth, sp)
        s, v = max(s, depth), max(v, nv)
    return k, n, s, program.num_params, v


def encode(program: Program, cap: Capacity, *, functions,
           var_index: Mapping[str, int], var_dims: Mapping[str, int],
           action_index: Mapping[str, int]) -> Encoded:
    """Compiles a (type-checked) program to a padded tape of capacity `cap`.

    Args:
      program: the program.
      cap: the bucket; must hold the program (see `measure`).
      functions: the `pm.FunctionSet` (or names) of the function table (opcode 3 + i is its
        i-th function).
      var_index / var_dims: memory variable name -> index / dimension.
      action_index: action name -> id.
    """
    functions = as_function_set(functions, "encode")
    fn_op = {f: OP_FN0 + i for i, f in enumerate(functions)}
    K, N, S, P, V, W = cap.K, cap.N, cap.S, cap.P, cap.V, cap.W
    ops = np.zeros((K, N), np.int32)
    args = np.zeros((K, N), np.int32)
    pos = np.zeros((K, N), np.int32)
    dims = np.zeros((K, N), np.int32)
    adims = np.zeros((K, N, 2), np.int32)
    act = np.full((K,), -1, np.int32)
    vdim = np.zeros((K, V), np.int32)
    pdim = np.zeros((P,), np.int32)
    params = np.zeros((P, W), np.float32)
    vidx = np.zeros((K, V), np.int32)
    slots: dict = {}
    param_paths: list = []
    var_paths: list = []
    need = measure(program)
    if need[0] > K or need[1] > N or need[2] > S or need[3] > P or need[4] > V:
        raise ValueError(f"encode: program needs capacity {need} (K, N, S, P, V), bucket is "
                         f"{(K, N, S, P, V)}.")
    for k, stmt in enumerate(program.statements):
        act[k] = action_index[stmt.name]
        seq: list = []
        _postfix(stmt.arg, (k,), seq)
        sp, nv = 0, 0
        dim_stack: list[int] = []
        for n, (node, path) in enumerate(seq):
            if isinstance(node, Var):
                ops[k, n], args[k, n], pos[k, n] = OP_VAR, nv, sp
                d = int(var_dims[node.name])
                vdim[k, nv], vidx[k, nv] = d, var_index[node.name]
                var_paths.append(((k, nv), path))
                nv += 1
                sp += 1
            elif isinstance(node, Param):
                key = ("n", node.name) if node.name is not None else ("p", path)
                if key not in slots:
                    slots[key] = len(slots)
                    param_paths.append([])
                j = slots[key]
                param_paths[j].append(path)
                d = node.dim
                if d > W:
                    raise ValueError(f"encode: parameter {node} wider than W={W}.")
                pdim[j] = d
                params[j, :d] = node.value
                ops[k, n], args[k, n], pos[k, n] = OP_PARAM, j, sp
                sp += 1
            else:
                fn = functions[node.fn]
                arg_dims = dim_stack[len(dim_stack) - fn.arity:]
                del dim_stack[len(dim_stack) - fn.arity:]
                d = int(fn.type_rule(tuple(arg_dims)))
                sp -= fn.arity
                ops[k, n], pos[k, n] = fn_op[node.fn], sp
                adims[k, n, :fn.arity] = arg_dims
                sp += 1
            dims[k, n] = d
            dim_stack.append(d)
        # no-op padding keeps the result at stack position 0
    return Encoded(Tape(ops, args, pos, dims, adims, act, vdim, pdim), params, vidx,
                   param_paths, var_paths, need)


def stack_encoded(encs: Sequence[Encoded]):
    """Stacks encodings along a new leading B axis: (Tape [B, ...], params, vidx)."""
    tape = Tape(*[np.stack([getattr(e.tape, f) for e in encs]) for f in Tape._fields])
    return tape, np.stack([e.params for e in encs]), np.stack([e.vidx for e in encs])
