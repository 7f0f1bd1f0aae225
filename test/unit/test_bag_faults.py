"""
The bag layer on its own (no rclpy).

Storage faults in the writer, finishing a file in place, and the log-time origin of the timeline.
"""
import errno
import os

import pytest

from gear_rig_sim import bag as bagmod
from gear_rig_sim.bag import writer as writer_mod
from gear_rig_sim.bag.finish import finish_in_place, scan_records
from gear_rig_sim.bag.msgdefs import message_definition, type_hash
from gear_rig_sim.bag.recover import recover_bag
from gear_rig_sim.bag.timeline import LogTimeline

STRING = 'std_msgs/msg/String'


def string_cdr(i: int) -> bytes:
    text = f'message {i:06d}'.encode() + b'\0'
    return b'\x00\x01\x00\x00' + len(text).to_bytes(4, 'little') + text


def read_all(bag_dir):
    from rosbags.rosbag2 import Reader
    with Reader(bag_dir) as reader:
        return [(t, raw) for _, t, raw in reader.messages()], reader.message_count


class FailingWrites:
    """
    Make os.write behave as a small disk.

    The bag's .mcap files may hold ``capacity`` bytes in all (a truncated file gives its space
    back); a write beyond it is cut short, the next one raises ``code``.
    """

    def __init__(self, monkeypatch, capacity, code=errno.ENOSPC):
        self.capacity = capacity
        self.code = code
        self.real = os.write
        monkeypatch.setattr(writer_mod.os, 'write', self.write)

    def write(self, fd, data):
        name = os.readlink(f'/proc/self/fd/{fd}')
        if not name.endswith('.mcap'):
            return self.real(fd, data)
        bag = os.path.dirname(name)
        used = sum(os.path.getsize(os.path.join(bag, f)) for f in os.listdir(bag)
                   if f.endswith('.mcap') and os.path.isfile(os.path.join(bag, f)))
        room = self.capacity - used
        if room <= 0:
            raise OSError(self.code, os.strerror(self.code))
        return self.real(fd, bytes(data)[:room])


def fill(w, n=100_000):
    """Write until the writer faults; the number of messages handed over."""
    topic = w.add_topic('/text', STRING, message_definition(STRING), [], type_hash(STRING))
    for i in range(n):
        try:
            w.write(topic, 1_000_000 * i, string_cdr(i))
        except bagmod.BagError:
            return i + 1
    return n


@pytest.mark.parametrize('code', [errno.ENOSPC, errno.EFBIG, errno.EIO])
def test_a_failed_chunk_write_leaves_a_finished_file_with_every_whole_chunk(
        tmp_path, monkeypatch, code):
    w = bagmod.BagWriter(tmp_path / 'b', chunk_size=8192, compression='none')
    FailingWrites(monkeypatch, 60_000, code)
    handed = fill(w)
    fault = w.fault
    assert isinstance(fault, writer_mod.StorageFault) and fault.errno == code
    assert fault.finished and fault.metadata_written and fault.lost > 0
    monkeypatch.undo()
    with pytest.raises(writer_mod.StorageFault):      # stopped for good
        w.write(0, 1 << 62, string_cdr(0))
    w.close()                                          # a no-op after the fault
    msgs, count = read_all(tmp_path / 'b')
    assert count == len(msgs) == w.message_count == handed - fault.lost
    assert [raw for _, raw in msgs] == [string_cdr(i) for i in range(len(msgs))]
    assert not (tmp_path / 'b' / '.space_reserve').exists()


def test_when_not_even_the_index_fits_the_file_is_cut_at_a_record_and_recover_finishes_it(
        tmp_path, monkeypatch):
    w = bagmod.BagWriter(tmp_path / 'b', chunk_size=8192, compression='zstd')
    topic = w.add_topic('/text', STRING, message_definition(STRING), [], type_hash(STRING))
    for i in range(2000):
        w.write(topic, 1_000_000 * i, string_cdr(i))
    w.flush()
    written = w.message_count
    path = tmp_path / 'b' / 'b_0.mcap'
    FailingWrites(monkeypatch, path.stat().st_size)   # full: not even a summary fits
    w.write(topic, 1_000_000 * 2000, string_cdr(2000))
    with pytest.raises(writer_mod.StorageFault) as info:
        w.flush()
    assert not info.value.finished and info.value.as_dict()['needs_recover']
    assert w.message_count == written
    monkeypatch.undo()
    assert not bagmod.has_footer(path)
    recover_bag(tmp_path / 'b', log=lambda m: None)
    msgs, count = read_all(tmp_path / 'b')
    assert count == len(msgs) == written


def test_metadata_that_cannot_be_written_is_reported(tmp_path, monkeypatch):
    w = bagmod.BagWriter(tmp_path / 'b', chunk_size=8192, compression='none')
    FailingWrites(monkeypatch, 30_000)

    def full(*args):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    monkeypatch.setattr(writer_mod, 'write_metadata_file', full)
    fill(w)
    assert w.fault.finished and not w.fault.metadata_written


def test_a_split_file_that_cannot_be_created_keeps_the_closed_files(tmp_path):
    w = bagmod.BagWriter(tmp_path / 'b', chunk_size=4096, max_bag_size=20_000,
                         compression='none')
    (tmp_path / 'b' / 'b_1.mcap').mkdir()
    handed = fill(w)
    assert w.fault.errno == errno.EISDIR and w.fault.operation == 'split' and w.fault.finished
    msgs, count = read_all(tmp_path / 'b')
    assert count == len(msgs) == handed - 1 == w.message_count


def test_an_output_that_cannot_be_created_is_one_bag_error(tmp_path):
    (tmp_path / 'file').write_text('x')
    with pytest.raises(bagmod.BagError, match='cannot create .*Not a directory'):
        bagmod.BagWriter(tmp_path / 'file' / 'bag')
    with pytest.raises(bagmod.BagError, match='already exists'):
        bagmod.BagWriter(tmp_path / 'file')


def test_finish_in_place_indexes_a_file_cut_between_records(tmp_path):
    from mcap.reader import make_reader
    w = bagmod.BagWriter(tmp_path / 'b', chunk_size=2048, compression='lz4')
    topic = w.add_topic('/text', STRING, message_definition(STRING), [], type_hash(STRING))
    for i in range(500):
        w.write(topic, 1000 * i, string_cdr(i))
    w.flush()
    end = w._good_end
    schemas, channels = w._records
    path = tmp_path / 'b' / 'b_0.mcap'
    w._stream.close()                 # as if the process had died here
    with open(path, 'ab') as f:
        f.write(b'\x06 half a chunk')     # a partial record after the last whole one
    stats = finish_in_place(path, end, schemas, channels)
    assert stats.message_count == 500 and stats.start == 0 and stats.end == 499_000
    with open(path, 'rb') as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary.statistics.message_count == 500
        assert len(summary.chunk_indexes) == stats.chunks > 1
        got = [m.data for _, _, m in reader.iter_messages()]
    assert got == [string_cdr(i) for i in range(500)]
    with pytest.raises(bagmod.BagError, match='already finished'):
        scan_records(path, path.stat().st_size)


# ------------------------------------------------------------------------------- time origin
class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def timeline():
    out = []
    clock = Clock()
    tl = LogTimeline(lambda i, log, data, pub, seq: out.append((i, log, pub, data)), 0.5,
                     clock=clock)
    return tl, out, clock


def test_messages_before_any_sim_time_are_logged_at_the_first_sim_stamped_message():
    tl, out, clock = timeline()
    tl.add_stream(0)                                   # /joint_states, a sim-time stream
    tl.push(1, None, b'diag before any sim time')     # /diagnostics: no sim time yet
    clock.t = 0.2
    tl.observe(50_000_000_000)
    tl.push(0, 50_000_000_000, b'js 50 s', stream=0)
    tl.push(1, 49_990_000_000, b'diag stamped just before')
    clock.t = 1.0
    tl.release()
    assert [(log, data) for _, log, _, data in out] == [
        (50_000_000_000, b'js 50 s'), (50_000_000_000, b'diag before any sim time'),
        (50_000_000_000, b'diag stamped just before')]
    assert out[1][2] == 50_000_000_000 and out[2][2] == 49_990_000_000   # publish_time
    assert tl.origin == 50_000_000_000 and tl.raised_to_origin == 1 and tl.clamped == 0


def test_without_a_sim_time_stream_nothing_waits_for_an_origin():
    tl, out, clock = timeline()
    tl.push(1, None, b'a')
    clock.t = 1.0
    tl.release()
    assert [(log, data) for _, log, _, data in out] == [(0, b'a')]


def test_a_silent_sim_stream_holds_early_messages_until_close():
    tl, out, clock = timeline()
    tl.add_stream(0)
    tl.push(1, None, b'a')
    clock.t = 5.0
    tl.release()
    assert out == [] and tl.buffered == 1
    tl.release(everything=True)
    assert [(log, data) for _, log, _, data in out] == [(0, b'a')]
