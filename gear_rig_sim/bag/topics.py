"""
What the recorder knows about each recorded topic.

How its log time is found, its counts and its losses. Pure (no rclpy): the node feeds it serialized
bytes and DDS's sequence numbers.
"""
from __future__ import annotations

from ..common.cdr import dte_batch_peek, stamp_ns

# how a topic's log time is found (docs/recording.md, "Log time is sim time")
MODE_TRUSTED_STAMP, MODE_DTE_BATCH, MODE_CHECKED_STAMP, MODE_SIM_NOW = range(4)
MODE_NAMES = ('stamp (sim source)', 'dte_batch last sample', 'stamp if sim time',
              'latest sim time')
SIM_TIME_MODES = (MODE_TRUSTED_STAMP, MODE_DTE_BATCH)


class TopicState:
    __slots__ = ('name', 'type', 'index', 'mode', 'subscription', 'count', 'bytes', 'last_seq',
                 'first_seq', 'seq_dropped', 'seq_gaps', 'seq_resets', 'dds_lost',
                 'last_pub_seq', 'dds_gaps', 'single_publisher', 'incompatible')

    def __init__(self, name, type_, index, mode):
        self.name, self.type, self.index, self.mode = name, type_, index, mode
        self.subscription = None
        self.count = self.bytes = 0
        self.first_seq = self.last_seq = None
        self.seq_dropped = self.seq_gaps = self.seq_resets = 0
        self.dds_lost = self.dds_gaps = self.incompatible = 0
        self.last_pub_seq = None
        self.single_publisher = False

    @property
    def sim_time_source(self) -> bool:
        """Its messages carry sim time (they move the recorder's sim clock)."""
        return self.mode in SIM_TIME_MODES

    @property
    def drops(self) -> int:
        # three independent counts of the same losses: the largest is the best lower bound
        return max(self.seq_dropped, self.dds_lost, self.dds_gaps)

    def time_of(self, data, sim_now: int | None, tolerance_ns: int):
        """
        ``(t, warning)``.

        The message's own time in ns (None: it has none, because no sim time is known yet) and a
        warning about a dte_batch sequence jump (or None).
        """
        mode = self.mode
        if mode == MODE_TRUSTED_STAMP:
            t = stamp_ns(data)
            return (sim_now if t is None else t), None
        if mode == MODE_DTE_BATCH:
            peek = dte_batch_peek(data)
            if peek is None:
                return sim_now, None
            seq, t = peek
            return t, self._sequence(seq)
        if mode == MODE_CHECKED_STAMP and sim_now is not None:
            t = stamp_ns(data)
            if t is None or t > sim_now + tolerance_ns:
                t = sim_now
            return t, None
        return sim_now, None

    def _sequence(self, seq: int):
        last = self.last_seq
        self.last_seq = seq
        if last is None:
            self.first_seq = seq
        elif seq > last + 1:
            self.seq_gaps += 1
            self.seq_dropped += seq - last - 1
            return (f'{self.name}: sequence gap {last} -> {seq}: {seq - last - 1} batch(es) '
                    'lost before the recorder')
        elif seq <= last:
            self.seq_resets += 1
            return f'{self.name}: sequence went back {last} -> {seq} (sim restarted?)'
        return None

    def count_message(self, size: int, pub_seq: int) -> None:
        """One message of ``size`` bytes with DDS publication sequence number ``pub_seq``."""
        self.count += 1
        self.bytes += size
        if self.single_publisher and pub_seq:
            last = self.last_pub_seq
            if last is not None and pub_seq > last + 1:
                self.dds_gaps += pub_seq - last - 1
            self.last_pub_seq = pub_seq
        else:
            self.last_pub_seq = None

    def as_dict(self) -> dict:
        d = {'type': self.type, 'messages': self.count, 'bytes': self.bytes,
             'log_time_from': MODE_NAMES[self.mode], 'dropped': self.drops,
             'dds_lost': self.dds_lost, 'dds_sequence_gaps': self.dds_gaps}
        if self.mode == MODE_DTE_BATCH:
            d['sequence'] = {'first': self.first_seq, 'last': self.last_seq,
                             'gaps': self.seq_gaps, 'dropped': self.seq_dropped,
                             'resets': self.seq_resets}
        if self.incompatible:
            d['incompatible_publishers'] = self.incompatible
        return d
