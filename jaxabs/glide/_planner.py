"""Tower-building planner (thesis 3.4.3.1, Fig. 12a).

A plan is a tuple of `(action, object, location)` string triples with actions `pick` / `place`:
`pick` takes a cube from its own location `<cube>-location`; the first `place` goes to the
`building-area` and each later one `atop-<previous cube>`. Every location symbol of a `place`
refers to the building area, which `localise` combines.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Sequence

import numpy as np

from jaxabs.glide import _checks

__all__ = ["Plan", "TowerTask", "enumerate_plans", "plan_log_prior", "BUILDING_AREA",
           "cube_location", "location_group"]

Plan = tuple[tuple[str, str, str], ...]

BUILDING_AREA = "building-area"
SPARE_AREA = "spare-area"


def cube_location(cube: str) -> str:
    """The location symbol where `cube` starts: `<cube>-location`."""
    return f"{cube}-location"


def location_group(location: str) -> str:
    """The physical item a location symbol refers to (`atop-*` -> the building area)."""
    if location.startswith("atop-"):
        return BUILDING_AREA
    return location


@dataclasses.dataclass(frozen=True)
class TowerTask:
    """Build a tower of cubes (Fig. 12c).

    Attributes:
      cubes: names of the cubes on the table.
      order: the tower from bottom to top; `None` means any order of all `cubes` is a solution.
      max_detours: plans may also put up to this many cubes on the `spare-area` first (pick,
        place on the spare area, pick again later), giving longer plans.
      length_bias: prior bias towards shorter plans, `log p(P) = -length_bias * len(P) + c`.
    """

    cubes: tuple[str, ...] = ("red", "green", "blue", "yellow", "magenta")
    order: tuple[str, ...] | None = None
    max_detours: int = 0
    length_bias: float = 0.0

    def __post_init__(self):
        fn = "TowerTask"
        for name in ("cubes",) + (("order",) if self.order is not None else ()):
            v = getattr(self, name)
            if isinstance(v, str) or not isinstance(v, (tuple, list)) or not all(
                    isinstance(c, str) and c for c in v):
                raise TypeError(f"{fn}: `{name}` must be a tuple of non-empty str, got {v!r}.")
        _checks.integer(fn, "max_detours", self.max_detours)
        _checks.real(fn, "length_bias", self.length_bias)
        if len(set(self.cubes)) != len(self.cubes) or not self.cubes:
            raise ValueError(
                f"TowerTask: `cubes` must be distinct and non-empty, got {self.cubes}.")
        if self.order is not None and not set(self.order) <= set(self.cubes):
            raise ValueError(f"TowerTask: `order` {self.order} uses cubes not in {self.cubes}.")
        if self.max_detours < 0:
            raise ValueError(f"TowerTask: `max_detours` must be >= 0, got {self.max_detours}.")


def _tower_plan(order: Sequence[str], detours: Sequence[str] = ()) -> Plan:
    steps: list[tuple[str, str, str]] = []
    for c in detours:
        steps += [("pick", c, cube_location(c)), ("place", c, SPARE_AREA)]
    prev = None
    for c in order:
        src = SPARE_AREA if c in detours else cube_location(c)
        steps.append(("pick", c, src))
        steps.append(("place", c, BUILDING_AREA if prev is None else f"atop-{prev}"))
        prev = c
    return tuple(steps)


def enumerate_plans(task: TowerTask) -> list[Plan]:
    """All plans solving a tower task, in a deterministic order (Fig. 12a).

    Args:
      task: a `TowerTask`.

    Returns:
      a list of plans; each plan is a tuple of `(action, object, location)` string triples.

    Example:
      >>> plans = enumerate_plans(TowerTask(order=("blue", "red")))
      >>> plans[0][:2]
      (('pick', 'blue', 'blue-location'), ('place', 'blue', 'building-area'))
    """
    if not isinstance(task, TowerTask):
        raise TypeError(f"enumerate_plans: `task` must be a TowerTask, got {type(task).__name__}.")
    orders = [task.order] if task.order is not None else list(itertools.permutations(task.cubes))
    plans: list[Plan] = []
    for order in orders:
        for k in range(task.max_detours + 1):
            # A detour cube goes to the spare area before the tower starts (one at a time, the
            # spare area holds one cube), so only k <= 1 detours are physically distinct here.
            if k > 1:
                break
            for det in itertools.combinations(order[1:], k):
                plans.append(_tower_plan(order, det))
    return plans


def plan_log_prior(plans: Sequence[Plan], length_bias: float = 0.0) -> np.ndarray:
    """`[P]` normalised log-probabilities of the plans (uniform, or biased to short plans)."""
    plans = _checks.plans("plan_log_prior", plans)
    length_bias = _checks.real("plan_log_prior", "length_bias", length_bias)
    lengths = np.array([len(p) for p in plans], np.float64)
    logits = -length_bias * lengths
    return logits - (np.log(np.sum(np.exp(logits - logits.max()))) + logits.max())

