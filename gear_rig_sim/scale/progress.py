r"""
The console line of a multi-case run: cases done of total, points per second and an ETA.

It draws only when its stream is a terminal, overwriting itself with ``\\r``; on a pipe or a
file it writes nothing, so logs and tests see only the commands' own lines. Other output goes
through :meth:`ProgressLine.write`, which clears the line first and draws it again after.
"""
from __future__ import annotations

import time


class ProgressLine:
    """``label: 3/8 cases, 412 points/s, ~25 s left``: tasks weighted by their points."""

    def __init__(self, stream, total: int, weights: list[int] | None = None, label: str = ''):
        self.stream = stream
        self.on = bool(getattr(stream, 'isatty', lambda: False)())
        self.total = total
        self.weights = list(weights) if weights is not None else [1] * total
        self.points_total = sum(self.weights)
        self.label = f'{label}: ' if label else ''
        self.done = 0
        self.points_done = 0
        self.t0 = time.monotonic()
        self.width = 0

    def advance(self, index: int) -> None:
        """Task ``index`` has finished (whatever its outcome)."""
        self.done += 1
        self.points_done += self.weights[index]
        self.draw()

    def text(self) -> str:
        el = time.monotonic() - self.t0
        rate = self.points_done / el if el > 0 else 0.0
        left = self.points_total - self.points_done
        eta = f'~{left / rate:.0f} s left' if rate > 0 else 'ETA when the first case is in'
        return (f'{self.label}{self.done}/{self.total} cases, {rate:.0f} points/s, {eta} '
                f'({el:.0f} s)')

    def draw(self) -> None:
        if not self.on:
            return
        t = self.text()
        self.width = max(self.width, len(t))
        self.stream.write('\r' + t.ljust(self.width))
        self.stream.flush()

    def clear(self) -> None:
        if self.on and self.width:
            self.stream.write('\r' + ' ' * self.width + '\r')
            self.stream.flush()

    def write(self, text: str) -> None:
        """Write a line of other output without tearing the progress line."""
        self.clear()
        self.stream.write(text)
        self.stream.flush()
        if self.done < self.total:
            self.draw()

    def close(self) -> None:
        self.clear()
        self.width = 0
