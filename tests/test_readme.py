"""The README's Python examples run as written (each in a fresh interpreter)."""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"
BLOCKS = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


def test_readme_has_examples_and_both_setup_commands():
    text = README.read_text()
    assert 'pip install -e ".[dev]" && python -m benchmarks quick' in text
    assert 'pip install -e ".[dev]" && pytest' in text
    assert len(BLOCKS) >= 1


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
