"""Packaging: what the library imports when it loads is what a plain `pip install jaxabs` gives.

Two checks. (1) Every third-party module imported at module level anywhere in `jaxabs/` (the
statements a module runs on import, including those under a module-level `if`/`try`) belongs to
a distribution named in `[project].dependencies`, not only in an extra. (2) With every
optional-extra module made unimportable, every module of the package still imports (a fresh
interpreter, so nothing cached hides a missing dependency).
"""

from __future__ import annotations

import ast
import importlib.metadata
import os
import re
import subprocess
import sys
import textwrap
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "jaxabs"


def _requirement_name(req: str) -> str:
    return re.match(r"[A-Za-z0-9_.\-]+", req).group(0).lower().replace("_", "-")


def _pyproject():
    return tomllib.loads((ROOT / "pyproject.toml").read_text())


def _runtime_distributions() -> set[str]:
    return {_requirement_name(r) for r in _pyproject()["project"]["dependencies"]}


def _extra_distributions() -> set[str]:
    extras = _pyproject()["project"]["optional-dependencies"]
    names = {_requirement_name(r) for reqs in extras.values() for r in reqs}
    return names - {"jaxabs"}


def _load_time_imports(tree: ast.Module) -> set[str]:
    """Top-level module names imported by statements that run when the module loads."""
    found: set[str] = set()

    def visit(body):
        for node in body:
            if isinstance(node, ast.Import):
                found.update(a.name.split(".")[0] for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                found.add(node.module.split(".")[0])
            elif isinstance(node, ast.If):
                visit(node.body)
                visit(node.orelse)
            elif isinstance(node, ast.Try):
                visit(node.body)
                visit(node.orelse)
                visit(node.finalbody)
                for h in node.handlers:
                    visit(h.body)
            elif isinstance(node, ast.With):
                visit(node.body)

    visit(tree.body)
    return found


def test_load_time_imports_are_declared_runtime_dependencies():
    declared = _runtime_distributions()
    owners = importlib.metadata.packages_distributions()
    undeclared = []
    for path in sorted(PACKAGE.rglob("*.py")):
        for mod in _load_time_imports(ast.parse(path.read_text(), str(path))):
            if mod in sys.stdlib_module_names or mod in ("jaxabs", "__future__"):
                continue
            dists = {d.lower().replace("_", "-") for d in owners.get(mod, [])}
            if not dists & declared:
                undeclared.append(f"{path.relative_to(ROOT)}: {mod} (from {sorted(dists)})")
    assert not undeclared, "module-level imports of undeclared packages:\n" + "\n".join(undeclared)


def test_the_checker_sees_nested_module_level_imports():
    tree = ast.parse(textwrap.dedent("""
        import a.b
        from c import d
        try:
            import e
        except ImportError:
            import f
        if True:
            from g.h import i
        def later():
            import lazy
        class K:
            import also_lazy
    """))
    assert _load_time_imports(tree) == {"a", "c", "e", "f", "g"}


def test_every_module_imports_without_optional_extras(tmp_path):
    # module names of the optional extras (sympy, the peers, the test tools)
    owners = importlib.metadata.packages_distributions()
    extras = _extra_distributions()
    blocked = sorted({m for m, ds in owners.items()
                      if {d.lower().replace("_", "-") for d in ds} & extras
                      and not {d.lower().replace("_", "-") for d in ds} & _runtime_distributions()})
    assert "sympy" in blocked
    script = tmp_path / "plain.py"
    script.write_text(textwrap.dedent(f"""
        import importlib, importlib.abc, pkgutil, sys
        BLOCKED = set({blocked!r})

        class Block(importlib.abc.MetaPathFinder):
            def find_spec(self, name, path=None, target=None):
                if name.split(".")[0] in BLOCKED:
                    raise ModuleNotFoundError(f"No module named {{name!r}} (blocked)", name=name)
                return None

        sys.meta_path.insert(0, Block())
        import jaxabs
        names = [m.name for m in pkgutil.walk_packages(jaxabs.__path__, "jaxabs.")]
        for name in names:
            importlib.import_module(name)
        print(len(names))
    """))
    env = dict(os.environ, JAX_PLATFORMS="cpu", PYTHONPATH=str(ROOT))
    res = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                         env=env, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    assert int(res.stdout.split()[-1]) > 20


def test_sympy_paths_name_the_extra_when_it_is_missing(tmp_path):
    script = tmp_path / "nosympy.py"
    script.write_text(textwrap.dedent("""
        import sys
        sys.modules["sympy"] = None          # makes `import sympy` raise ModuleNotFoundError
        from jaxabs import pimachine as pm
        prog = pm.parse("(y (+ x 1.0))")
        assert pm.fast_key(prog)             # the search's key needs no sympy
        try:
            pm.canonical_key(prog)
        except ModuleNotFoundError as e:
            assert "jaxabs[sympy]" in str(e), e
            print("named")
    """))
    env = dict(os.environ, JAX_PLATFORMS="cpu", PYTHONPATH=str(ROOT))
    res = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                         env=env, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    assert res.stdout.strip() == "named"
