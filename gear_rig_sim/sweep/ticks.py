"""
How a ROS sweep cuts each point into ticks of the sim, so that its windows are exact.

The sim is paused and stepped: the average window is always exactly one tick
(``steps_per_tick = average_steps``) and the settle window is as many ticks of the same length
as fit, plus one tick of the remainder. The integration does not depend on how the steps are
cut into ticks, so the results are bit for bit those of an offline sweep.
"""
from __future__ import annotations

from dataclasses import dataclass

from ..model.params import BY_NAME

#: At most this many ticks per ~/step call (the sim's dte_batch history is 1000 deep).
MAX_CALL_TICKS = 500
#: Largest tick the sim accepts (its steps_per_tick maximum).
MAX_TICK_STEPS = int(BY_NAME['steps_per_tick'].maximum)


def tick_plan(settle_steps: int, average_steps: int) -> list[tuple[int, int]]:
    """(steps_per_tick, ticks) segments of one point; its last tick is the average window."""
    q, r = divmod(settle_steps, average_steps)
    segs: list[list[int]] = []
    if q:
        segs.append([average_steps, q])
    if r:
        segs.append([r, 1])
    if segs and segs[-1][0] == average_steps:
        segs[-1][1] += 1
    else:
        segs.append([average_steps, 1])
    calls = []
    for steps, ticks in segs:
        while ticks > 0:
            k = min(ticks, MAX_CALL_TICKS)
            calls.append((steps, k))
            ticks -= k
    return calls


@dataclass(frozen=True)
class Call:
    """One ~/step call: ``ticks`` ticks of ``steps`` at mesh frequency ``f``."""

    point: int
    points: int
    direction: str
    f: float
    steps: int
    ticks: int
    first: bool          # the first call of its point (the speed changes)
    last: bool           # its last tick is the point's average window

    @property
    def label(self) -> str:
        return f'point {self.point + 1}/{self.points} ({self.direction} {self.f:.1f} Hz): '


def step_calls(plan: list[tuple[str, float]], settle_steps: int, average_steps: int
               ) -> list[Call]:
    """Every ~/step call of a stepped sweep, in order."""
    n = len(plan)
    ticks = tick_plan(settle_steps, average_steps)
    return [Call(i, n, direction, float(f), steps, k, j == 0, j == len(ticks) - 1)
            for i, (direction, f) in enumerate(plan)
            for j, (steps, k) in enumerate(ticks)]
