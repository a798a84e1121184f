"""Security invariants of the source tree (issue 9): no eval/exec, no unpickling, no network.

A static scan (Python's `ast`) of every module under `jaxabs/` and `benchmarks/`: calls of
`eval`/`exec`/`compile`/`__import__`, imports of serialisers that execute code on load
(pickle, dill, shelve, marshal, joblib), `allow_pickle=True`, and network clients (urllib,
requests, http, socket). Checkpoints are msgpack; the parser tokenises and never evaluates.
"""

import ast
from pathlib import Path

import pytest

from jaxabs import pimachine as pm

ROOT = Path(__file__).resolve().parents[2]
SOURCES = sorted([*ROOT.glob("jaxabs/**/*.py"), *ROOT.glob("benchmarks/**/*.py")])
BANNED_CALLS = {"eval", "exec", "compile", "__import__"}
BANNED_MODULES = {"pickle", "cPickle", "dill", "shelve", "marshal", "joblib", "cloudpickle",
                  "urllib", "requests", "http", "socket", "ftplib", "httpx", "aiohttp"}


def _violations(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            f = node.func
            if isinstance(f, ast.Name) and f.id in BANNED_CALLS:
                out.append(f"line {node.lineno}: call of {f.id}()")
            for kw in node.keywords:
                if kw.arg == "allow_pickle" and not (isinstance(kw.value, ast.Constant)
                                                     and kw.value.value is False):
                    out.append(f"line {node.lineno}: allow_pickle={ast.unparse(kw.value)}")
        elif isinstance(node, ast.Import):
            out += [f"line {node.lineno}: import {a.name}" for a in node.names
                    if a.name.split(".")[0] in BANNED_MODULES]
        elif isinstance(node, ast.ImportFrom) and node.module \
                and node.module.split(".")[0] in BANNED_MODULES:
            out.append(f"line {node.lineno}: from {node.module} import ...")
    return out


def test_scan_covers_the_tree():
    names = {p.relative_to(ROOT).as_posix() for p in SOURCES}
    assert {"jaxabs/_checkpoint.py", "jaxabs/pimachine/_dsl.py"} <= names and len(names) > 40


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_no_eval_pickle_or_network(path):
    assert _violations(path) == []


def test_scanner_finds_violations(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("import pickle\nfrom urllib.request import urlopen\n"
                   "x = eval('1')\nimport numpy as np\nnp.load('f', allow_pickle=True)\n")
    assert len(_violations(bad)) == 4


def test_parser_never_evaluates(tmp_path):
    marker = tmp_path / "pwned"
    text = f"(accel (+ x __import__('os').system('touch {marker}')))"
    with pytest.raises(pm.ParseError, match=r"^unknown function \"'os'\" \(known: "):
        pm.parse(text)
    prog = pm.parse("(accel (+ x __import__))")  # a symbol, nothing more
    assert prog.variables() == ["__import__", "x"] and not marker.exists()
