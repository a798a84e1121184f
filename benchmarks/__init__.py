"""The vmapped benchmark harness: `python -m benchmarks --help`.

Suites live in `benchmarks/suites/<name>.py` and register themselves with
`@register(...)`; see `benchmarks/suites/bridge.py` for the pattern.
"""

from benchmarks._harness import Context as Context
from benchmarks._harness import format_table as format_table
from benchmarks._harness import time_jitted as time_jitted
from benchmarks._registry import register as register
from benchmarks._settings import Setting as Setting

__all__ = ["Context", "Setting", "format_table", "register", "time_jitted"]
