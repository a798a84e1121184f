"""jaxabs: learning structured task abstractions in JAX.

Neural networks perceive *symbols*; programs act on them. Three methods of
S. Penkov, *Learning Structured Task Related Abstractions* (PhD thesis):

- `jaxabs.glide`: grounding plan symbols from eye tracking (ch. 3).
- `jaxabs.perceptor`: perceptor gradients through black-box programs (ch. 4).
- `jaxabs.pimachine`: program induction from traces, the pi-machine (ch. 5).
- `jaxabs.loop`: the two joined, demonstrations -> program -> perceptor (sec. 6.2.2).

Shared utilities live at the top level: `host_program` (the bridge to Python
task programs), `Progress`/`run_chunked`, checkpoints and batch sharding.
"""

from jaxabs._checkpoint import latest_checkpoint as latest_checkpoint
from jaxabs._checkpoint import read_checkpoint_meta as read_checkpoint_meta
from jaxabs._checkpoint import restore_checkpoint as restore_checkpoint
from jaxabs._checkpoint import save_checkpoint as save_checkpoint
from jaxabs._host_program import HostProgram as HostProgram
from jaxabs._host_program import HostProgramError as HostProgramError
from jaxabs._host_program import host_program as host_program
from jaxabs._host_program import host_program_errors as host_program_errors
from jaxabs._progress import Progress as Progress
from jaxabs._progress import run_chunked as run_chunked
from jaxabs._sharding import batch_mesh as batch_mesh
from jaxabs._sharding import pad_batch as pad_batch
from jaxabs._sharding import shard_batch as shard_batch
from jaxabs._version import __version__ as __version__

__all__ = [
    "HostProgram",
    "HostProgramError",
    "Progress",
    "__version__",
    "batch_mesh",
    "host_program",
    "host_program_errors",
    "latest_checkpoint",
    "pad_batch",
    "read_checkpoint_meta",
    "restore_checkpoint",
    "run_chunked",
    "save_checkpoint",
    "shard_batch",
]
