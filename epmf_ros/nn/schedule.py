"""The learning-rate schedule: a factor of the peak rate, a function of the global step only (so a resumed
run continues it exactly).

Linear warm-up over `warmup_epochs`, then either one cosine from 1 to `min_factor` at the last step
("cosine", the paper's) or cosine cycles with warm restarts (SGDR, Loshchilov and Hutter, "restarts"): the
first cycle `cycle_epochs` long, each next one `cycle_mult` times longer, each from 1 down to `min_factor`;
the last cycle is cut at the end of the run, so choose `epochs` as a sum of whole cycles (5 + 10 + 20 = 35
with cycle_epochs 5, cycle_mult 2) to end at the bottom of one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

SCHEDULE_KINDS = ("cosine", "restarts")


@dataclass(frozen=True)
class Schedule:
    kind: str = "cosine"
    cycle_epochs: float = 5.0  # restarts: the first cycle's length (after the warm-up)
    cycle_mult: float = 2.0  # restarts: each cycle this many times longer than the one before
    min_factor: float = 0.0  # the bottom of each cosine, a fraction of the peak rate

    def __post_init__(self) -> None:
        if self.kind not in SCHEDULE_KINDS:
            raise ValueError(f"schedule.kind {self.kind!r} is not one of {', '.join(SCHEDULE_KINDS)}")
        if self.cycle_epochs <= 0 or self.cycle_mult < 1 or not 0 <= self.min_factor < 1:
            raise ValueError("schedule: expected cycle_epochs > 0, cycle_mult >= 1, 0 <= min_factor < 1")


def _cosine(t: float, length: float, floor: float) -> float:
    return floor + (1.0 - floor) * 0.5 * (1.0 + math.cos(math.pi * t / max(length, 1)))


def lr_factor(
    step: int, steps_per_epoch: int, epochs: int, warmup_epochs: float, schedule: Schedule
) -> float:
    total = epochs * steps_per_epoch
    warmup = min(int(round(warmup_epochs * steps_per_epoch)), total - 1)
    if step < warmup:
        return (step + 1) / warmup
    t = step - warmup
    if schedule.kind == "cosine":
        return _cosine(t, total - warmup, schedule.min_factor)
    length = max(1, int(round(schedule.cycle_epochs * steps_per_epoch)))
    while t >= length:  # a handful of cycles: the loop is over cycles, not steps
        t -= length
        length = max(1, int(round(length * schedule.cycle_mult)))
    return _cosine(t, length, schedule.min_factor)
