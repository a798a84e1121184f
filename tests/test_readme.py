"""The Python examples of the README and the guide run as written, each in a fresh interpreter;
they assert what they print, so a broken example fails."""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = (README, ROOT / "docs" / "guide.md")
BLOCKS = [b for doc in DOCS
          for b in re.findall(r"```python\n(.*?)```", doc.read_text(), flags=re.S)]


def test_readme_has_examples_and_both_setup_commands():
    text = README.read_text()
    assert 'pip install -e ".[dev]" && python -m benchmarks quick' in text
    assert 'pip install -e ".[dev]" && pytest' in text
    assert len(BLOCKS) >= 1
    assert len(text.splitlines()) <= 200, "the README reads in 5 minutes: keep it <= 200 lines"


def test_every_example_asserts_its_result():
    for i, block in enumerate(BLOCKS):
        assert "assert " in block, f"example {i} prints without asserting:\n{block}"


# Examples that take > 30 s on a 2-core CPU run with `-m slow` (their APIs have unit tests).
SLOW = {i for i, b in enumerate(BLOCKS) if "pong.record_game" in b}


@pytest.mark.parametrize(
    "index", [pytest.param(i, marks=pytest.mark.slow) if i in SLOW else i
              for i in range(len(BLOCKS))])
def test_readme_example_runs(index, tmp_path):
    script = tmp_path / f"example_{index}.py"
    script.write_text(BLOCKS[index])
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    res = subprocess.run(
        [sys.executable, str(script)],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env=env,
        timeout=300,
    )
    assert res.returncode == 0, f"README example {index} failed:\n{BLOCKS[index]}\n{res.stderr}"
