"""Importing jaxabs prints nothing that is not ours; a dependency's other output still shows."""

import os
import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _run(code: str, tmp_path=None, extra_path=None):
    env = dict(os.environ, JAX_PLATFORMS="cpu",
               PYTHONPATH=os.pathsep.join(str(p) for p in (extra_path, ROOT) if p))
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True,
                          text=True, env=env, timeout=300)


def test_importing_every_subpackage_prints_nothing():
    res = _run("""
        import jaxabs, jaxabs.perceptor, jaxabs.perceptor.envs, jaxabs.pimachine
        import jaxabs.glide, jaxabs.infer
    """)
    assert res.returncode == 0, res.stderr
    assert res.stdout == "" and res.stderr == "", (res.stdout, res.stderr)


def test_import_quietly_drops_only_the_known_probe_lines(tmp_path):
    (tmp_path / "chatty.py").write_text(
        "print('Failed to import warp: No module named warp')\n"
        "print('Failed to import mujoco_warp: No module named \\'warp\\'')\n"
        "print('a real message from a dependency')\n")
    res = _run("""
        from jaxabs._quiet import import_quietly
        m = import_quietly("chatty")
        import_quietly("chatty")   # cached: nothing printed twice
        print("done", m.__name__)
    """, extra_path=tmp_path)
    assert res.returncode == 0, res.stderr
    assert res.stdout == "a real message from a dependency\ndone chatty\n"
