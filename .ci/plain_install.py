"""CI, plain install: every module of jaxabs imports, and the examples of the README and
docs/guide.md run.

Run from a fresh venv made with a plain `pip install .` (no extras). The README examples that
need the peers (baselines extra) or that are slow (marked in tests/test_readme.py) are skipped.
"""

import os
import pkgutil
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import jaxabs

root = Path(__file__).resolve().parents[1]
names = [m.name for m in pkgutil.walk_packages(jaxabs.__path__, "jaxabs.")]
for name in names:
    __import__(name)
print(f"plain install: imported jaxabs and its {len(names)} modules")

BASELINES = ("pysindy", "gplearn", "pyoperon", "kozax", "ruptures", "hmmlearn", "sklearn", "sympy")
SLOW = ("record_game",)  # as tests/test_readme.py: > 30 s on 2 cores, APIs unit-tested
blocks = [b for doc in (root / "README.md", root / "docs" / "guide.md")
          for b in re.findall(r"```python\n(.*?)```", doc.read_text(), flags=re.S)]
ran = 0
for i, block in enumerate(blocks):
    if any(b in block for b in BASELINES + SLOW):
        print(f"README example {i}: skipped (needs the baselines extra or is slow)")
        continue
    with tempfile.TemporaryDirectory() as tmp:
        script = Path(tmp) / f"example_{i}.py"
        script.write_text(block)
        res = subprocess.run([sys.executable, str(script)], cwd=tmp, capture_output=True,
                             text=True, env=dict(os.environ, JAX_PLATFORMS="cpu"), timeout=600)
    if res.returncode != 0:
        print(f"README example {i} failed under a plain install:\n{block}\n{res.stderr}",
              file=sys.stderr)
        sys.exit(1)
    ran += 1
print(f"plain install: {ran} README examples ran")
