"""Low-level GLIDE building blocks, public for benchmarks and advanced users.

`glide.infer_segments` is `prepare` (argument checks, padding) followed by one method. Here each
step is available on its own, so a caller can prepare a problem once, run one method at a time
and time the compiled calls:

* `prepare(fixations, plans, *, lambda_m, lambda_s, d_max, plan_log_prior=None, bucket=256)
  -> Problem`
* `segment_alg1(key, problem, *, num_samples)` — thesis Alg. 1 (`method="is"`)
* `segment_is_dp(key, problem, *, num_samples)` — `method="is-dp"`
* `segment_dp(problem)` — `method="dp"`
* `segment_mixture(problem, config=None)` — `method="mixture"`
* `project_np(points, intrinsics, camera_to_world)` — float64 NumPy twin of
  `glide.project_points` (host-side, for many points at once).
* `METHODS` — the method names `infer_segments` accepts.
"""

from jaxabs.glide._infer import METHODS as METHODS
from jaxabs.glide._infer_alg1 import segment_alg1 as segment_alg1
from jaxabs.glide._infer_dp import segment_dp as segment_dp
from jaxabs.glide._infer_is_dp import segment_is_dp as segment_is_dp
from jaxabs.glide._infer_mixture import segment_mixture as segment_mixture
from jaxabs.glide._render import project_np as project_np
from jaxabs.glide._segmentation import Problem as Problem
from jaxabs.glide._segmentation import prepare as prepare

__all__ = ["METHODS", "Problem", "prepare", "project_np", "segment_alg1", "segment_dp",
           "segment_is_dp", "segment_mixture"]
