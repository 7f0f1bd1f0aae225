"""
The ``dte_batch`` stream as a sweep reads it: every batch checked, and a point's row from them.

A sweep through ROS measures nothing itself. It reads the sim's lossless ``dte_batch`` stream
(layout in :mod:`gear_rig_sim.common.interface`) and checks every batch, so that a lost, foreign
or early batch fails the point loudly instead of giving a wrong number:

* consecutive ``H_SEQUENCE`` and ``H_FIRST_STEP``, ``H_DTE_BEFORE`` equal to the previous
  batch's last sample, the epoch of the sweep's reset, an unchanged backlash and dt
  (:meth:`BatchStream.check_stream`);
* the tick ran as commanded: the sample count, the revision of the sweep's last parameter change
  and the mesh frequency at the tick's start and end (:meth:`BatchStream.check_run`).

:func:`point_row` rebuilds a point's statistics from its batches exactly as the kernel
accumulates them, so the row is bit for bit what ``run_sweep`` computes.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..common import interface as ifc
from ..model import kernel as K
from ..model.gear_pair import GearPair
from ..model.metrics import accumulate_samples, from_accumulator
from ..response.point import ANALYSIS_COLUMNS, SIDE_KEYS, AnalysisSettings, analyse_point
from .runner import point_row as leading_columns


class StreamError(RuntimeError):
    """A batch that is not the one the sweep asked for; the text names the point and why."""


@dataclass
class Expected:
    """What the batches of one ~/step call must show."""

    f: float                 # commanded mesh frequency [Hz]
    steps: int               # samples per batch (the tick length)
    rev: int | None          # parameter revision in force (None: take the first batch's)


class BatchStream:
    """The sweep's position in the sim's stream, advanced by every checked batch."""

    def __init__(self, next_seq: int, epoch: int):
        self.next_seq = next_seq
        self.epoch = epoch
        self.next_step: int | None = None
        self.last_dte: float | None = None
        self.half_backlash: float | None = None
        self.dt: float | None = None
        self.steps = 0               # samples received

    def is_stale(self, header) -> bool:
        """
        Tell whether a batch was published before the sweep's reset.

        Such a batch was queued from a playing sim.
        """
        return int(header[ifc.H_SEQUENCE]) < self.next_seq

    def check(self, h, s, expected: Expected, label: str) -> None:
        self.check_stream(h, s, label)      # a gap first: it explains whatever follows
        self.check_run(h, s, expected, label)

    def check_run(self, h, s, expected: Expected, label: str) -> None:
        """Check that the batch ran as the sweep commanded: tick size, revision, frequency."""
        seq = int(h[ifc.H_SEQUENCE])
        if s.size != expected.steps:
            raise StreamError(f'{label}dte_batch {seq} has {s.size} samples, expected a tick '
                              f'of {expected.steps}')
        rev = int(h[ifc.H_REVISION])
        if expected.rev is None:             # the first batch after the reset
            expected.rev = rev
        elif rev != expected.rev:
            raise StreamError(f'{label}dte_batch {seq} runs with parameter revision {rev}, '
                              f'expected {expected.rev}: another client changed the sim '
                              'during the sweep')
        f = expected.f
        if h[ifc.H_MESH_FREQUENCY] != f or h[ifc.H_MESH_FREQUENCY_END] != f:
            raise StreamError(f'{label}dte_batch {seq} ran at {h[ifc.H_MESH_FREQUENCY]!r} .. '
                              f'{h[ifc.H_MESH_FREQUENCY_END]!r} Hz, commanded {f!r} Hz')

    def check_stream(self, h, s, label: str) -> None:
        """
        Check that the batch is the next of the sweep's epoch.

        None lost, none re-initialised.
        """
        seq = int(h[ifc.H_SEQUENCE])
        if seq != self.next_seq:
            raise StreamError(f'{label}lost dte_batch: expected sequence {self.next_seq}, '
                              f'got {seq}')
        first = int(h[ifc.H_FIRST_STEP])
        if self.next_step is not None and first != self.next_step:
            raise StreamError(f'{label}dte_batch {seq} starts at step {first}, expected '
                              f'{self.next_step}')
        if self.last_dte is not None and h[ifc.H_DTE_BEFORE] != self.last_dte:
            raise StreamError(f'{label}dte_batch {seq} does not continue the previous one '
                              '(H_DTE_BEFORE differs from its last sample)')
        if int(h[ifc.H_EPOCH]) != self.epoch:
            raise StreamError(f'{label}the sim was re-initialised during the sweep (epoch '
                              f'{int(h[ifc.H_EPOCH])}, the sweep reset it to {self.epoch})')
        if self.half_backlash is None:
            self.half_backlash = float(h[ifc.H_HALF_BACKLASH])
            self.dt = float(h[ifc.H_DT])
        elif h[ifc.H_HALF_BACKLASH] != self.half_backlash or h[ifc.H_DT] != self.dt:
            raise StreamError(f'{label}backlash or dt changed during the sweep')
        self.next_seq = seq + 1
        self.next_step = first + s.size
        self.last_dte = float(s[-1])
        self.steps += s.size


#: the kernel accumulator entries a dte_batch header carries (the samples give the others)
_HEADER_SUMS = ((K.A_IN_DISENGAGED, ifc.H_CLUTCH_IN_DISENGAGED),
                (K.A_OUT_DISENGAGED, ifc.H_CLUTCH_OUT_DISENGAGED),
                (K.A_IN_EVENTS, ifc.H_CLUTCH_IN_EVENTS),
                (K.A_OUT_EVENTS, ifc.H_CLUTCH_OUT_EVENTS),
                (K.A_SUM_THETA1, ifc.H_SUM_THETA1), (K.A_SUM_THETA2, ifc.H_SUM_THETA2))


def window_samples(batches) -> np.ndarray:
    """
    Return the average window's DTE samples from a point's batches.

    ``batches`` is ``[(header, samples), ...]``.
    """
    return batches[-1][1] if len(batches) == 1 else np.concatenate([b[1] for b in batches])


def point_row(direction: str, index: int, f: float, teeth: int, batches) -> tuple[dict, float]:
    """
    Return a point's CSV row from the batches of its average window, and the sim time it ended.

    One batch (stepped mode) carries the kernel's own counters for the window; several (live
    mode) are summed. The DTE sums are rebuilt from the samples in the kernel's order.
    """
    row = leading_columns(direction, index, f, teeth)
    h0, h, s = batches[0][0], batches[-1][0], batches[-1][1]
    acc = accumulate_samples(window_samples(batches), float(h0[ifc.H_DTE_BEFORE]),
                             float(h0[ifc.H_HALF_BACKLASH]))
    for a, k in _HEADER_SUMS:
        total = h0[k]
        for b in batches[1:]:
            total += b[0][k]
        acc[a] = total
    stats = from_accumulator(acc).as_dict()
    stats.pop('steps')
    row.update(stats)
    row['status'] = 'ok'
    return row, float(h[ifc.H_FIRST_TIME] + (s.size - 1) * h[ifc.H_DT])


def analyse_batches(model: GearPair, batches, settings: AnalysisSettings) -> tuple[dict, dict]:
    """
    Return the analysis columns and side-file arrays of a point, from its window's batches.

    The last batch's header carries the state the window ended in (``H_END_STATE``,
    ``H_END_CLOCK``); the analysis runs on copies of it with the window's samples, exactly as
    ``run_sweep`` runs it on its own state, so the columns are the same bit for bit.
    """
    h = batches[-1][0]
    y = np.array(h[ifc.H_END_STATE:ifc.H_END_STATE + 6], dtype=float)
    clock = np.array(h[ifc.H_END_CLOCK:ifc.H_END_CLOCK + 4], dtype=float)
    res = analyse_point(model, y, clock, np.asarray(window_samples(batches)), settings)
    return {k: res[k] for k in ANALYSIS_COLUMNS}, {k: res[k] for k in SIDE_KEYS}
