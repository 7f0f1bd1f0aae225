"""
Log time for a recording: the sim clock, the reorder buffer and the bag's time origin.

Pure (no rclpy): the recorder node tells a :class:`LogTimeline` what arrived and when; the
timeline decides each message's log time and hands messages to ``write`` in log-time order.
The rules are in docs/recording.md ("Log time is sim time"):

* ``observe(t)``: a sim-time source (``/clock``, a Header-stamped rig topic, ``dte_batch``)
  moved the sim clock to ``t`` ns.
* ``push(...)``: a message with its own time ``t`` (``None``: no sim time is known yet, so the
  message has no time of its own) waits in a heap ordered by time for ``hold`` seconds of wall
  time and until the watermark (the lowest latest-time over the sim-time streams) has reached
  it; if the stream holding the watermark back has been silent for ``hold`` itself, that
  second wait is skipped.
* **The time origin**: a bag starts at its first message stamped in sim time. Until one has
  been written, every other message that leaves the heap is held back (not written); the
  first sim-stamped message fixes the origin, and the held messages are then written at the
  origin. Nothing is ever logged before the origin: a later message with an earlier time is
  raised to it (``raised_to_origin``). A message below the last written log time is clamped
  to it (``clamped``), so the file is always in log-time order. ``publish_time`` is the
  message's own time before either adjustment (the origin if it had none).
* Only a recording with a sim-time stream (a rig topic or ``/clock`` subscribed) has an
  origin. If none of its sim-time streams ever delivers (no sim running), the held messages
  are written at close (or once more than ``max_buffered`` are held) at their own time, 0 if
  they had none; without any sim-time stream nothing is held for the origin.
"""
from __future__ import annotations

import heapq
import itertools
import time
from typing import Callable

MAX_BUFFERED = 200_000     # messages held for reordering at most (bounds memory)


class LogTimeline:
    """Orders messages by log time and writes them with ``write(index, log, data, pub, seq)``."""

    def __init__(self, write: Callable, hold: float, *, max_buffered: int = MAX_BUFFERED,
                 clock: Callable[[], float] = time.monotonic):
        self._write = write
        self._hold = hold
        self._max = max_buffered
        self._clock = clock
        self.sim_now: int | None = None      # the latest sim time seen (ns), None: none yet
        self.origin: int | None = None       # the log time of the first sim-stamped message
        self.last_log = 0
        self.clamped = 0
        self.raised_to_origin = 0
        self.first_wall: float | None = None
        self._heap: list = []
        self._early: list = []               # left the heap before the origin was known
        self._arrivals = itertools.count()
        self._streams: dict = {}             # sim-time stream -> (latest t, wall time)

    # --- input
    def add_stream(self, key) -> None:
        """Hold the watermark for a new sim-time stream until it delivers something."""
        self._streams[key] = (-1, self._clock())

    def observe(self, t: int) -> None:
        """Note that a sim-time source says the sim is at ``t`` ns."""
        if self.sim_now is None or t > self.sim_now:
            self.sim_now = t

    def push(self, index: int, t: int | None, data, pub_seq: int = 0, stream=None) -> None:
        """
        Hold one message; ``stream`` is its sim-time stream's key (a sim-stamped message),.

        ``t`` None if it has no time (no sim time known yet). Writes what is safe to write.
        """
        now = self._clock()
        if self.first_wall is None:
            self.first_wall = now
        sim = stream is not None
        heapq.heappush(self._heap, (-1 if t is None else t, next(self._arrivals), index, data,
                                    pub_seq, now, sim, t is None))
        if sim:
            self._streams[stream] = (t, now)
        self.release(now)

    # --- output
    @property
    def buffered(self) -> int:
        """Messages in memory, not yet written."""
        return len(self._heap) + len(self._early)

    def release(self, now: float | None = None, everything: bool = False) -> None:
        """Write every message that is safe to write (all of them with ``everything``)."""
        heap = self._heap
        if now is None:
            now = self._clock()
        horizon = now - self._hold
        if self._streams:
            watermark, seen = min(self._streams.values())
        else:
            watermark, seen = -1, horizon
        stalled = seen <= horizon
        while heap:
            item = heap[0]
            if not (everything or len(heap) > self._max
                    or (item[5] <= horizon and (item[0] <= watermark or stalled))):
                break
            heapq.heappop(heap)
            if self.origin is None and self._streams:
                if not item[6]:
                    self._early.append(item)
                    continue
                self.origin = item[0]
                self._emit(item)
                early, self._early = self._early, []
                for e in early:
                    self._emit(e)
                continue
            self._emit(item)
        if self.origin is None and self._early and (everything or len(self._early) > self._max):
            early, self._early = self._early, []
            for e in sorted(early):
                self._emit(e)

    def _emit(self, item) -> None:
        t, _, index, data, pub_seq, _, _, untimed = item
        if untimed:
            t = self.origin if self.origin is not None else 0
        log_time = t
        if self.origin is not None and log_time < self.origin:
            log_time = self.origin
            if not untimed:
                self.raised_to_origin += 1
        if log_time < self.last_log:
            log_time = self.last_log
            self.clamped += 1
        self.last_log = log_time
        self._write(index, log_time, data, t, pub_seq)

    def drop_buffered(self) -> int:
        """Forget every message in memory (after a storage fault); how many there were."""
        n = self.buffered
        self._heap.clear()
        self._early.clear()
        return n
