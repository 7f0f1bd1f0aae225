"""
replay: a recorded bag into Rerun (.rrd file, a running viewer, or a spawned one).

    ros2 run gear_rig_sim replay <bag> [-o out.rrd] [--connect [URL] | --spawn] [--sweep-csv F]
                                       [--spectra F.npz | --no-spectra]

What is logged, and how, is :mod:`gear_rig_sim.viz.rerun_map` (entities, timeline ``sim_time``,
blueprint), the same mapping ``live_view`` uses on the running rig, plus, with the sweep's side
file, :mod:`gear_rig_sim.viz.spectra_map` (each point's order spectrum, the waterfalls). This
module reads the bag: JointState and ``dte_batch`` straight from their CDR bytes
(:mod:`gear_rig_sim.common.cdr`), a recorded ``/parameter_events`` with mcap-ros2-support.
Nothing here imports rclpy.

Exit codes: 0 done; 2 bad input, with one line naming it: a missing bag, a damaged bag (a
recorder that was killed: run ``recover`` on it first), a missing or unreadable ``--sweep-csv``,
a missing or damaged side file or one of another sweep, an output that cannot be written, a bad
option value.
"""
from __future__ import annotations

import argparse
import csv
import struct
import sys
import zlib
from pathlib import Path

import numpy as np

from ..bag.layout import BagError, mcap_files
from ..common import interface as ifc
from ..common.cdr import float64_multiarray_values, joint_state_fields
from ..response.sidefile import side_file_path
from ..viz.rerun_map import (APP_ID, RigMap, Streams, blueprint, odte_row, parameter_changes,
                             stride_for)
from ..viz.spectra_map import (SpectraError, SpectraMap, load_spectra, point_times,
                               waterfall_directions)

MAX_FRAMES = 5000
EXIT_BAD_INPUT = 2


def _damage_errors() -> tuple:
    """Return what the MCAP reader raises on a file cut short or corrupt."""
    from mcap.exceptions import McapError
    errors = [McapError, EOFError, struct.error, zlib.error, ValueError, KeyError, IndexError]
    try:
        import zstandard
        errors.append(zstandard.ZstdError)
    except ImportError:
        pass
    try:
        import lz4.frame  # noqa: F401  (lz4 raises RuntimeError on a bad frame)
        errors.append(RuntimeError)
    except ImportError:
        pass
    return tuple(errors)


class DamagedBag(Exception):
    """A file of the bag cannot be read to its end."""

    def __init__(self, path, exc):
        super().__init__(f'{path}: cannot be read ({type(exc).__name__}: '
                         f'{" ".join(str(exc).split())[:160]})')
        self.path = path


# ------------------------------------------------------------------------------- reading
class BagData:
    """Everything the replay shows, gathered from one pass over the bag."""

    def __init__(self):
        self.dte_v = []           # per batch: samples [m]
        self.batch_t = []         # per batch: time of last sample [s]
        self.batch_header = []    # per batch: header values
        self.mesh = []            # (t, dte, force)
        self.joints = []          # (t, [names], [positions])
        self.engaged = []         # (t, [names], [positions])
        self.odte = []            # (t, direction, fm, odte)
        self.parameters = []      # (t, [(name, value)]) of the sim node
        self.topics = {}

    @property
    def dte_samples(self) -> int:
        return int(sum(len(v) for v in self.dte_v))


def _ns_to_s(ns: int) -> float:
    return ns * 1e-9


def read_bag(path, dte_topic=f'/{ifc.DTE_BATCH}', ns='', sim_node='sim_node') -> BagData:
    """
    Read the bag (a bag directory or a single .mcap) in one pass, in log-time order.

    Raises :class:`DamagedBag` naming the file that cannot be read to its end.
    """
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    path = Path(path)
    files = [path] if path.is_file() else mcap_files(path)
    if not files:
        raise BagError(f'{path}: no .mcap files')
    js, ms, ce = (f'{ns}/{ifc.JOINT_STATES}', f'{ns}/{ifc.MESH_STATE}',
                  f'{ns}/{ifc.CLUTCH_ENGAGED}')
    odte_topic = f'/{ifc.SWEEP_ODTE}'
    events_topic = '/parameter_events'
    node_fqn = f'{ns}/{sim_node}'
    wanted = {dte_topic, js, ms, ce, odte_topic, events_topic}
    out = BagData()
    decoders = DecoderFactory()
    cache = {}
    damaged = _damage_errors()
    for f in files:
        try:
            with open(f, 'rb') as fh:
                # with the chunk CRCs checked: zeros in an uncompressed (raw) zstd block would
                # otherwise decode to wrong samples without an error
                reader = make_reader(fh, validate_crcs=True)
                for schema, channel, message in reader.iter_messages(log_time_order=True):
                    _take(out, schema, channel, message, wanted, dte_topic, js, ms, ce,
                          odte_topic, events_topic, node_fqn, decoders, cache)
        except damaged as exc:
            raise DamagedBag(f, exc) from None
    return out


def _take(out, schema, channel, message, wanted, dte_topic, js, ms, ce, odte_topic,
          events_topic, node_fqn, decoders, cache):
    topic = channel.topic
    out.topics[topic] = out.topics.get(topic, 0) + 1
    if topic not in wanted:
        return
    if topic == dte_topic:
        try:
            offset, values = float64_multiarray_values(message.data)
        except (ValueError, IndexError, struct.error):
            return
        head = np.array(values[:ifc.DTE_HEADER_SIZE])
        if head.size < ifc.DTE_HEADER_SIZE:
            return
        samples = np.array(values[max(offset, ifc.DTE_HEADER_SIZE):])
        out.dte_v.append(samples)
        out.batch_t.append(head[ifc.H_FIRST_TIME] + head[ifc.H_DT] * max(samples.size - 1, 0))
        out.batch_header.append(head)
        return
    if topic == events_topic:
        decode = cache.get(schema.id)
        if decode is None:
            decode = cache[schema.id] = decoders.decoder_for(channel.message_encoding, schema)
        changes = parameter_changes(decode(message.data), node_fqn)
        if changes:
            out.parameters.append((_ns_to_s(message.log_time), changes))
        return
    try:
        stamp, names, position, velocity, _ = joint_state_fields(message.data)
    except ValueError:
        return
    t = stamp * 1e-9
    if topic == js:
        out.joints.append((t, names, list(position)))
    elif topic == ms:
        if position.size:
            out.mesh.append((t, float(position[0]), 0.0))
    elif topic == ce:
        out.engaged.append((t, names, list(position)))
    elif topic == odte_topic:
        row = odte_row(t, names, position, velocity)
        if row is not None:
            out.odte.append(row)


def read_sweep_csv(path) -> list:
    """Return the (t, direction, fm, odte) rows of a batch_sweep / sweep_node CSV (t: index)."""
    rows = []
    with open(path, newline='') as f:
        for i, row in enumerate(csv.DictReader(f)):
            try:
                rows.append((float(i), row['direction'], float(row['mesh_frequency_hz']),
                             float(row['odte_m'])))
            except (KeyError, ValueError):
                continue
    return rows


# ------------------------------------------------------------------------------- logging
def log_bag(rec, data: BagData, sweep_rows=None, max_dte_points=2_000_000, teeth=50,
            log=print, node: str = '', spectra=None) -> dict:
    """
    Log everything into the recording stream ``rec``; return sample counts per entity.

    Through the shared mapping (:class:`gear_rig_sim.viz.rerun_map.RigMap`, the one
    ``live_view`` uses too); ``spectra`` = (side file, the time of each of its points) adds the
    order spectra (:class:`gear_rig_sim.viz.spectra_map.SpectraMap`).
    """
    m = RigMap(Streams(rec), teeth=teeth, node=node)
    for t, changes in data.parameters:
        m.parameter_event(t, changes)
    # the angles first: the gear animation looks the vibration up by time
    if data.joints:
        m.joints(*zip(*data.joints))
    if data.engaged:
        m.engaged(*zip(*data.engaged))
    if data.mesh:
        m.mesh_state([t for t, _, _ in data.mesh], [d for _, d, _ in data.mesh])
    total = data.dte_samples
    k = stride_for(total, max_dte_points)
    if data.batch_header:
        logged = m.dte_batches(data.batch_header, data.dte_v, stride=k, max_frames=MAX_FRAMES)
        m.counts['dte_decimation'] = k
        what = 'logged at full rate' if k == 1 else f'every {k}th logged ({logged} points)'
        m.note(data.batch_t[0], f'DTE: {total} samples from {len(data.dte_v)} batches, {what}')
        log(f'DTE: {total} samples from {len(data.dte_v)} batches, {what}')
    rows = list(data.odte) or list(sweep_rows or [])
    if rows:
        m.odte(rows)
    if spectra is not None:
        side, times = spectra
        sm = SpectraMap(m.out, side)
        sm.point_spectra(times)
        sm.waterfalls()
        m.counts.update(sm.counts)
    counts = dict(m.counts)
    counts.pop('gears/frames', None)
    if m.counts.get('gears/frames'):
        counts['gears/frames'] = m.counts['gears/frames']
    return counts


# ------------------------------------------------------------------------------- main
def _error(text: str) -> int:
    print(f'replay: error: {text}', file=sys.stderr)
    return EXIT_BAD_INPUT


def _check_writable(path: str) -> str | None:
    """Return why ``path`` cannot be written (None if it can): tried by creating it."""
    try:
        with open(path, 'ab'):
            pass
    except OSError as exc:
        return exc.strerror or str(exc)
    return None


def spectra_file(ns) -> Path | None:
    """Return the side file to show: ``--spectra``, else the one next to ``--sweep-csv``."""
    if ns.no_spectra:
        return None
    if ns.spectra:
        return Path(ns.spectra)
    if ns.sweep_csv:
        default = side_file_path(ns.sweep_csv)
        if default.exists():
            return default
    return None


def main(args=None):
    parser = argparse.ArgumentParser(
        prog='replay', description='Replay a gear_rig_sim bag into Rerun (file, viewer or both).')
    parser.add_argument('bag', help='bag directory (metadata.yaml + .mcap) or one .mcap file')
    parser.add_argument('-o', '--output', help='write an .rrd file (default: <bag>/<bag name>.rrd '
                        'unless --connect or --spawn is given)')
    target = parser.add_mutually_exclusive_group()
    target.add_argument('--connect', nargs='?', const='rerun+http://127.0.0.1:9876/proxy',
                        metavar='URL', help='stream to a running viewer (default %(const)s)')
    target.add_argument('--spawn', action='store_true', help='start a viewer and stream to it')
    parser.add_argument('--sweep-csv', help='ODTE points from a batch_sweep / sweep_node CSV, '
                        'when the bag has no /sweep/odte')
    spectra = parser.add_mutually_exclusive_group()
    spectra.add_argument('--spectra', metavar='FILE.npz', help="the sweep's side file: each "
                         "point's order spectrum and the waterfalls (default: "
                         '<sweep-csv stem>_spectra.npz next to --sweep-csv, if it is there)')
    spectra.add_argument('--no-spectra', action='store_true',
                         help='leave the side file out even if it is next to --sweep-csv')
    parser.add_argument('--max-dte-points', type=int, default=2_000_000,
                        help='log every k-th DTE sample so at most this many are logged '
                        '(0 = always full rate; default %(default)s)')
    parser.add_argument('--teeth', type=int, default=50, help='teeth per gear in the animation '
                        '(gear1_teeth; default %(default)s, Table 1)')
    parser.add_argument('--sim-namespace', default='', help='namespace of the recorded sim node')
    parser.add_argument('--sim-node', default='sim_node', help='name of the recorded sim node '
                        '(its /parameter_events, if recorded, become parameter events)')
    ns = parser.parse_args(args if args is not None else sys.argv[1:])

    if ns.teeth < 1:
        return _error(f'--teeth {ns.teeth}: needs at least 1 tooth per gear')
    if ns.max_dte_points < 0:
        return _error(f'--max-dte-points {ns.max_dte_points}: must be 0 (full rate) or more')
    bag_path = Path(ns.bag)
    if not bag_path.exists():
        return _error(f'{bag_path} does not exist')
    sweep_rows = None
    if ns.sweep_csv:
        try:
            sweep_rows = read_sweep_csv(ns.sweep_csv)
        except (OSError, UnicodeDecodeError, csv.Error) as exc:
            reason = getattr(exc, 'strerror', None) or str(exc)
            return _error(f'--sweep-csv {ns.sweep_csv}: {reason}')
        if not sweep_rows:
            return _error(f'--sweep-csv {ns.sweep_csv}: no ODTE rows (needs the columns '
                          'direction, mesh_frequency_hz, odte_m)')
    spectra_path, side = spectra_file(ns), None
    named = (f'--spectra {spectra_path}' if ns.spectra else
             f'side file {spectra_path} next to --sweep-csv (--no-spectra leaves it out)')
    if spectra_path is not None:
        try:
            side = load_spectra(spectra_path)
        except SpectraError as exc:
            return _error(f'{named}: {exc}')
    name = bag_path.stem if bag_path.is_file() else bag_path.name
    output = ns.output
    if output is None and not (ns.connect or ns.spawn):
        output = str((bag_path.parent if bag_path.is_file() else bag_path) / f'{name}.rrd')
    if output:
        existed = Path(output).exists()
        why = _check_writable(output)
        if why:
            return _error(f'-o {output}: cannot write ({why})')
        if not existed:
            Path(output).unlink()
    prefix = '/' + ns.sim_namespace.strip('/') if ns.sim_namespace.strip('/') else ''
    try:
        data = read_bag(bag_path, dte_topic=f'{prefix}/{ifc.DTE_BATCH}', ns=prefix,
                        sim_node=ns.sim_node)
    except DamagedBag as exc:
        return _error(f'{exc}; the recording was probably cut short (a killed recorder): run '
                      f'`recover {bag_path}` and replay again')
    except BagError as exc:
        return _error(str(exc))

    spectra = None
    if side is not None:
        times, matched = point_times(side, list(data.odte) or sweep_rows)
        if not matched:
            source = 'of the bag' if data.odte else 'of --sweep-csv'
            return _error(f'{named}: none of its {len(side)} points is among the '
                          f'{len(data.odte or sweep_rows)} ODTE points {source} (the side file '
                          'of another sweep?)')
        if matched < len(side):
            print(f'replay: {spectra_path}: the spectra of {len(side) - matched} of its '
                  f'{len(side)} points are left out (no ODTE point of theirs in the replay)')
        spectra = (side, times)

    import rerun as rr
    has_sweep = bool(data.odte or sweep_rows)
    heads = data.batch_header
    has_clutch = any(names for _, names, _ in data.engaged) or any(
        h[ifc.H_CLUTCH_IN_DISENGAGED] or h[ifc.H_CLUTCH_OUT_DISENGAGED] for h in heads)
    bp = blueprint(has_sweep, bool(data.batch_header or data.joints),
                   list(data.odte) or sweep_rows, has_clutch,
                   waterfall_directions(side) if side is not None else ())
    rec = rr.RecordingStream(APP_ID, recording_id=name)
    rec.set_log_time_enabled(False)
    rec.set_log_tick_enabled(False)
    sinks = []
    if output:
        sinks.append(rr.FileSink(output))
    if ns.spawn:
        # the native viewer on 127.0.0.1:9876 only (rr.spawn would listen on all interfaces);
        # it stays open after the replay
        from ..viz.viewer import DEFAULT_GRPC_PORT, grpc_url, port_open, spawn_viewer
        if not port_open('127.0.0.1', DEFAULT_GRPC_PORT):
            viewer = spawn_viewer('127.0.0.1', DEFAULT_GRPC_PORT, '75%', '1GiB')
            if not viewer.wait_listening('127.0.0.1', DEFAULT_GRPC_PORT):
                return _error('--spawn: the viewer did not start (is there a display?)')
        sinks.append(rr.GrpcSink(grpc_url('127.0.0.1', DEFAULT_GRPC_PORT)))
    elif ns.connect:
        sinks.append(rr.GrpcSink(ns.connect))
    rec.set_sinks(*sinks, default_blueprint=bp)
    counts = log_bag(rec, data, sweep_rows, ns.max_dte_points, ns.teeth,
                     node=f'{prefix}/{ns.sim_node}', spectra=spectra)
    rec.flush()
    rec.disconnect()
    where = output or ns.connect or 'the spawned viewer'
    print(f'replay: {sum(data.topics.values())} messages from {name} -> {where}; '
          + ', '.join(f'{k} {v}' for k, v in counts.items()))
    return 0


if __name__ == '__main__':
    sys.exit(main())
