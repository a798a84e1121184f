"""Imports that keep a dependency's known start-up chatter out of the user's output.

mujoco's MJX (imported by Brax) probes for its optional Warp backend on import and prints
`Failed to import warp: ...` and `Failed to import mujoco_warp: ...` to stdout when it is not
installed, which it never is for jaxabs. `import_quietly` imports a module with stdout
captured and prints back every captured line except those known probe lines, so anything
else a dependency prints (a real warning) still reaches the user. Warnings issued through
`warnings` or `logging` are not touched.
"""

from __future__ import annotations

import contextlib
import importlib
import io
import re
import sys

__all__ = ["KNOWN_CHATTER", "import_quietly"]

KNOWN_CHATTER = (
    re.compile(r"^Failed to import (mujoco_)?warp: No module named '?warp'?\s*$"),
)
"""Lines dropped from a quiet import's stdout: MJX's probe for its optional Warp backend."""


def import_quietly(name: str, drop=KNOWN_CHATTER):
    """`importlib.import_module(name)`, with the `drop` patterns' lines removed from stdout."""
    if name in sys.modules:
        return sys.modules[name]
    buf = io.StringIO()
    try:
        with contextlib.redirect_stdout(buf):
            module = importlib.import_module(name)
    finally:
        kept = [ln for ln in buf.getvalue().splitlines(keepends=True)
                if not any(p.match(ln.rstrip("\n")) for p in drop)]
        sys.stdout.write("".join(kept))
    return module
