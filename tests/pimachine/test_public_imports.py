"""benchmarks/ imports only public jaxabs names (private internals go through `pm.engine`)."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

ALLOWED: set[str] = set()  # every benchmark file imports only public names


def _private(module: str) -> bool:
    return module.split(".")[0] == "jaxabs" and any(p.startswith("_") for p in module.split("."))


def private_imports(path: Path) -> list[str]:
    """`file:line module[.name]` of every import of a private jaxabs module or name."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out += [f"{node.lineno} {a.name}" for a in node.names if _private(a.name)]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0 \
                and node.module.split(".")[0] == "jaxabs":
            if _private(node.module):
                out.append(f"{node.lineno} {node.module}")
            out += [f"{node.lineno} {node.module}.{a.name}" for a in node.names
                    if a.name.startswith("_")]
    return out


def test_private_import_scanner_catches_each_form(tmp_path):
    f = tmp_path / "x.py"
    f.write_text("import jaxabs.pimachine._tape\nfrom jaxabs.pimachine import _search, parse\n"
                 "from jaxabs._checkpoint import save\nfrom jaxabs.pimachine import engine\n"
                 "from benchmarks import _registry\n")
    assert private_imports(f) == ["1 jaxabs.pimachine._tape", "2 jaxabs.pimachine._search",
                                  "3 jaxabs._checkpoint"]


def test_benchmarks_import_only_public_names():
    found = {}
    for path in sorted((ROOT / "benchmarks").rglob("*.py")):
        rel = path.relative_to(ROOT).as_posix()
        hits = private_imports(path)
        if hits:
            found[rel] = hits
    offending = {k: v for k, v in found.items() if k not in ALLOWED}
    assert not offending, f"private jaxabs imports in benchmarks/: {offending}"
    stale = sorted(ALLOWED - set(found))
    assert not stale, f"allow-listed files no longer import private names: {stale}"
