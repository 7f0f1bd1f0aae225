"""replay: a recorded bag into Rerun (.rrd file, a running viewer, or a spawned one).

    ros2 run gear_rig_sim replay <bag> [-o out.rrd] [--connect [URL] | --spawn] [--sweep-csv F]

The recording has one timeline, ``sim_time`` (a duration: the bag's log time, which is sim
time), plus ``mesh_frequency_hz`` (a sequence, the ODTE points only; select it in the time
panel to see ODTE against mesh frequency as a regular plot). Entities:

``/dte/dte``               DTE of every integration step from ``dte_batch`` [m]: full rate unless
                           the bag holds more than ``--max-dte-points`` samples, then every k-th
                           sample (the replay prints k; ``--max-dte-points 0`` forces full rate)
``/dte/backlash_pos|neg`` +b and -b, the half backlash, from the batch header
``/dte/mesh_state``        DTE as the sim published it on ``mesh_state`` (tick rate)
``/clutch/engaged/<name>`` 1 engaged / 0 disengaged, from ``clutch_engaged``
``/clutch/disengaged_fraction/<in|out>``  share of each tick's steps disengaged (dte_batch)
``/angles/<joint>``        the four vibration angles of ``joint_states`` [rad]
``/mesh_frequency``        from the dte_batch header [Hz]
``/sweep/odte/<up|down>``  ODTE per sweep point [m] (``/sweep/odte`` topic, or ``--sweep-csv``)
``/sweep/plot/...``        ODTE against mesh frequency, up and down branches, as a 2D picture
``/gears/...``             the two gears turning (nominal rotation + vibration) and the mesh
                           state at the pitch point: green drive-side contact, amber in the
                           backlash gap, red back-side contact

Nothing here imports rclpy: messages are decoded with mcap-ros2-support, ``dte_batch`` straight
from its bytes with numpy.
"""
from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path

import numpy as np

from ..bag.layout import BagError, mcap_files
from ..common import interface as I
from ..common.cdr import float64_multiarray_values

APP_ID = 'gear_rig_sim'
TIMELINE = 'sim_time'
FREQ_TIMELINE = 'mesh_frequency_hz'
UP_COLOR = (230, 90, 40)
DOWN_COLOR = (40, 120, 230)
CONTACT_COLORS = {'contact': (60, 180, 75), 'gap': (245, 165, 35), 'back-side': (220, 40, 40)}
JOINT_COLORS = {'driver': (120, 120, 120), 'gear1': (230, 90, 40), 'gear2': (40, 120, 230),
                'load': (60, 160, 60)}
MAX_FRAMES = 5000


# ------------------------------------------------------------------------------- reading
class BagData:
    """Everything the replay shows, gathered from one pass over the bag."""

    def __init__(self):
        self.dte_t = []           # per batch: sample times [s] (numpy)
        self.dte_v = []           # per batch: samples [m]
        self.batch_t = []         # per batch: time of last sample [s]
        self.batch_header = []    # per batch: header values
        self.mesh = []            # (t, dte, force)
        self.joints = []          # (t, [names], [positions])
        self.engaged = []         # (t, [names], [positions])
        self.odte = []            # (t, direction, fm, odte)
        self.topics = {}

    @property
    def dte_samples(self) -> int:
        return int(sum(len(v) for v in self.dte_v))


def _ns_to_s(ns: int) -> float:
    return ns * 1e-9


def read_bag(path, dte_topic=f'/{I.DTE_BATCH}', ns='') -> BagData:
    """One pass over the bag (a bag directory or a single .mcap) in log-time order."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    path = Path(path)
    files = [path] if path.is_file() else mcap_files(path)
    if not files:
        raise BagError(f'{path}: no .mcap files')
    js, ms, ce = (f'{ns}/{I.JOINT_STATES}', f'{ns}/{I.MESH_STATE}', f'{ns}/{I.CLUTCH_ENGAGED}')
    odte_topic = f'/{I.SWEEP_ODTE}'
    wanted = {dte_topic, js, ms, ce, odte_topic}
    out = BagData()
    decoders = DecoderFactory()
    cache = {}
    for f in files:
        with open(f, 'rb') as fh:
            reader = make_reader(fh)
            for schema, channel, message in reader.iter_messages(log_time_order=True):
                out.topics[channel.topic] = out.topics.get(channel.topic, 0) + 1
                topic = channel.topic
                if topic not in wanted:
                    continue
                t = _ns_to_s(message.log_time)
                if topic == dte_topic:
                    try:
                        offset, values = float64_multiarray_values(message.data)
                    except (ValueError, IndexError):
                        continue
                    head = np.array(values[:I.DTE_HEADER_SIZE])
                    samples = np.array(values[max(offset, I.DTE_HEADER_SIZE):])
                    n = samples.size
                    t0 = head[I.H_FIRST_TIME]
                    out.dte_t.append(t0 + head[I.H_DT] * np.arange(n))
                    out.dte_v.append(samples)
                    out.batch_t.append(t0 + head[I.H_DT] * max(n - 1, 0))
                    out.batch_header.append(head)
                    continue
                decode = cache.get(schema.id)
                if decode is None:
                    decode = cache[schema.id] = decoders.decoder_for(channel.message_encoding,
                                                                     schema)
                msg = decode(message.data)
                stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
                if topic == js:
                    out.joints.append((stamp, list(msg.name), list(msg.position)))
                elif topic == ms:
                    if msg.position:
                        out.mesh.append((stamp, msg.position[0],
                                         msg.effort[0] if msg.effort else 0.0))
                elif topic == ce:
                    out.engaged.append((stamp, list(msg.name), list(msg.position)))
                elif topic == odte_topic and msg.name and msg.position and msg.velocity:
                    direction = 'down' if 'down' in msg.name[0] else 'up'
                    out.odte.append((stamp, direction, msg.velocity[0], msg.position[0]))
    return out


def read_sweep_csv(path) -> list:
    """(t, direction, fm, odte) rows of a batch_sweep / sweep_node CSV (t = point index)."""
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
def sweep_geometry(rows):
    """(x0, width, omax, scale) of the 2D ODTE picture: x = mesh frequency [kHz] from x0,
    y = -ODTE * scale (2D views have y pointing down), about 3:2."""
    f = np.array([r[2] for r in rows])
    o = np.array([r[3] for r in rows])
    fmin, fmax = float(f.min()), float(f.max())
    omax = float(np.nanmax(o)) if np.isfinite(o).any() and np.nanmax(o) > 0 else 1.0
    width = max(fmax - fmin, 1.0) / 1000.0
    return fmin / 1000.0, width, omax, -(width / 1.5) / omax


def blueprint(has_sweep: bool, has_gears: bool, sweep_rows=None, has_clutch: bool = True):
    import rerun.blueprint as rrb
    everything = rrb.TimeRange(start=rrb.TimeRangeBoundary.infinite(),
                               end=rrb.TimeRangeBoundary.infinite())

    def plot(origin, name):          # a time series over the whole run, not around the cursor
        return rrb.TimeSeriesView(origin=origin, name=name,
                                  axis_x=rrb.TimeAxis(view_range=everything))
    left = [plot('/dte', 'DTE [m]')]
    if has_clutch:                   # NC has no clutch, and an empty view says nothing
        left.append(plot('/clutch', 'Clutch engagement'))
    left.append(plot('/angles', 'Gear angles (vibration) [rad]'))
    right = []
    if has_sweep:
        bounds = None
        if sweep_rows:
            x0, width, _, _ = sweep_geometry(sweep_rows)
            h = width / 1.5
            bounds = rrb.VisualBounds2D(x_range=[x0 - 0.25 * width, x0 + 1.1 * width],
                                        y_range=[-1.15 * h, 0.2 * h])
        right.append(rrb.Spatial2DView(origin='/sweep/plot', visual_bounds=bounds,
                                       name='ODTE vs mesh frequency (up / down)'))
        right.append(plot('/sweep/odte', 'ODTE per point [m]'))
    if has_gears:
        right.append(rrb.Spatial2DView(origin='/gears', name='Gears and mesh state'))
    right.append(plot('/mesh_frequency', 'Mesh frequency [Hz]'))
    return rrb.Blueprint(
        rrb.Horizontal(rrb.Vertical(*left), rrb.Vertical(*right), column_shares=[3, 2]),
        rrb.BlueprintPanel(state='collapsed'), rrb.SelectionPanel(state='collapsed'),
        rrb.TimePanel(timeline=TIMELINE, state='collapsed'))


def gear_outline(teeth: int, radius: float, depth: float) -> np.ndarray:
    """A closed polyline of a spur gear (trapezoidal teeth), centred on the origin."""
    pts = []
    for k in range(teeth):
        a0 = 2 * math.pi * k / teeth
        step = 2 * math.pi / teeth
        for frac, r in ((0.0, radius - depth), (0.15, radius - depth), (0.3, radius + depth),
                        (0.55, radius + depth), (0.7, radius - depth)):
            a = a0 + frac * step
            pts.append((r * math.cos(a), r * math.sin(a)))
    pts.append(pts[0])
    return np.array(pts, dtype=np.float32)


def decimation_for(total: int, max_points: int) -> int:
    if max_points <= 0 or total <= max_points:
        return 1
    return int(math.ceil(total / max_points))


def log_bag(rec, data: BagData, sweep_rows=None, max_dte_points=2_000_000, teeth=50,
            log=print) -> dict:
    """Log everything into the recording stream ``rec``; returns sample counts per entity."""
    import rerun as rr
    counts = {}

    def series(entity, t, v, name, color=None, width=None, visible=None, points=False,
               aggregation=None):
        t = np.asarray(t, dtype=np.float64)
        v = np.asarray(v, dtype=np.float64)
        if t.size == 0:
            return
        if points:
            style = rr.SeriesPoints(names=name, colors=color, marker_sizes=width,
                                    visible_series=visible)
        else:
            style = rr.SeriesLines(names=name, colors=color, widths=width,
                                   visible_series=visible, aggregation_policy=aggregation)
        rec.log(entity, style, static=True)
        rec.send_columns(entity, indexes=[rr.TimeColumn(TIMELINE, duration=t)],
                         columns=rr.Scalars.columns(scalars=v))
        counts[entity] = counts.get(entity, 0) + int(t.size)

    # --- DTE, full rate or decimated ---
    total = data.dte_samples
    k = decimation_for(total, max_dte_points)
    if total:
        t = np.concatenate(data.dte_t)[::k]
        v = np.concatenate(data.dte_v)[::k]
        # zoomed out, the viewer draws the min-max envelope of the samples it merges, so the
        # oscillation stays visible instead of averaging away
        series('dte/dte', t, v, 'DTE' if k == 1 else f'DTE (every {k}th step)', (0, 200, 220), 1.0,
               aggregation='minmax')
        counts['dte_decimation'] = k
        log(f'DTE: {total} samples from {len(data.dte_v)} batches, '
            + ('logged at full rate' if k == 1 else f'every {k}th logged ({t.size} points)'))
        bt = np.array(data.batch_t)
        heads = np.array(data.batch_header)
        b = heads[:, I.H_HALF_BACKLASH]
        series('dte/backlash_pos', bt, b, '+b', (150, 150, 150), 0.5)
        # -b starts hidden (click it in the legend): it would squash the DTE to a flat line
        series('dte/backlash_neg', bt, -b, '-b', (150, 150, 150), 0.5, visible=False)
        series('mesh_frequency', bt, heads[:, I.H_MESH_FREQUENCY_END], 'mesh frequency',
               (90, 90, 200))
        n = np.array([len(x) for x in data.dte_v], dtype=float)
        n[n == 0] = 1
        for col, name in ((I.H_CLUTCH_IN_DISENGAGED, 'in'), (I.H_CLUTCH_OUT_DISENGAGED, 'out')):
            if np.any(heads[:, col]):
                series(f'clutch/disengaged_fraction/{name}', bt, heads[:, col] / n,
                       f'clutch_{name} disengaged fraction')
    if data.mesh:
        m = np.array([(t, d) for t, d, _ in data.mesh])
        # points, not a line: at tick rate (or decimated in fast mode) the DTE is aliased
        series('dte/mesh_state', m[:, 0], m[:, 1], 'DTE on mesh_state (tick rate)',
               (200, 60, 160), 3.0, points=True)

    # --- clutch engagement (step traces) ---
    by_name = {}
    for t, names, pos in data.engaged:
        for name, p in zip(names, pos):
            by_name.setdefault(name, []).append((t, p))
    for name, rows in by_name.items():
        a = np.array(rows)
        series(f'clutch/engaged/{name}', a[:, 0], a[:, 1], f'{name} engaged')

    # --- the four gear angles ---
    by_joint = {}
    for t, names, pos in data.joints:
        for name, p in zip(names, pos):
            by_joint.setdefault(name, []).append((t, p))
    for name, rows in by_joint.items():
        a = np.array(rows)
        series(f'angles/{name}', a[:, 0], a[:, 1], f'{name} [rad]', JOINT_COLORS.get(name))

    # --- ODTE against mesh frequency ---
    rows = list(data.odte) or list(sweep_rows or [])
    if rows:
        log_sweep(rec, rows, counts)

    # --- the animated gears ---
    if data.batch_header or data.joints:
        log_gears(rec, data, teeth, counts)
    return counts


def log_sweep(rec, rows, counts):
    import rerun as rr
    for direction, color in (('up', UP_COLOR), ('down', DOWN_COLOR)):
        pts = [(t, f, o) for t, d, f, o in rows if d == direction]
        if not pts:
            continue
        a = np.array(pts)
        entity = f'sweep/odte/{direction}'
        rec.log(entity, rr.SeriesPoints(names=f'ODTE {direction}', colors=color,
                                        marker_sizes=3.0), static=True)
        rec.send_columns(entity, indexes=[rr.TimeColumn(TIMELINE, duration=a[:, 0]),
                                          rr.TimeColumn(FREQ_TIMELINE,
                                                        sequence=np.round(a[:, 1]).astype(int))],
                         columns=rr.Scalars.columns(scalars=a[:, 2]))
        counts[entity] = len(pts)
    # a picture: x = mesh frequency [kHz], y = -ODTE scaled so the plot is about 3:2 (2D views
    # have y pointing down, so larger ODTE is drawn higher)
    x0, width, omax, scale = sweep_geometry(rows)
    fmin, fmax = x0 * 1000.0, (x0 + width) * 1000.0
    grey = (120, 120, 120)
    rec.log('sweep/plot/axes', rr.LineStrips2D(
        [[[x0, 0.0], [x0 + width, 0.0]], [[x0, 0.0], [x0, omax * scale]]],
        colors=grey, radii=width * 0.002), static=True)
    ticks = np.linspace(fmin, fmax, 3)
    rec.log('sweep/plot/x_ticks', rr.Points2D(
        np.c_[ticks / 1000.0, np.zeros_like(ticks)], radii=width * 0.004,
        labels=[f'{v:.0f} Hz' for v in ticks], colors=grey), static=True)
    yt = np.linspace(0.0, omax, 3)[1:]
    rec.log('sweep/plot/y_ticks', rr.Points2D(
        np.c_[np.full_like(yt, x0), yt * scale], radii=width * 0.004,
        labels=[f'ODTE {v * 1e6:.3g} um' for v in yt], colors=grey), static=True)
    for direction, color in (('up', UP_COLOR), ('down', DOWN_COLOR)):
        pts = sorted((r[2], r[3]) for r in rows if r[1] == direction and math.isfinite(r[3]))
        if not pts:
            continue
        xy = np.array([(fx / 1000.0, oy * scale) for fx, oy in pts])
        rec.log(f'sweep/plot/{direction}', rr.LineStrips2D([xy], colors=color,
                                                            radii=width * 0.002,
                                                            labels=[f'{direction} sweep']),
                static=True)
        rec.log(f'sweep/plot/{direction}_points', rr.Points2D(xy, colors=color,
                                                              radii=width * 0.004), static=True)
        counts[f'sweep/plot/{direction}'] = len(pts)


def log_gears(rec, data: BagData, teeth: int, counts):
    """Two equal gears (the paper's Table 1) meshing at the origin's right; angle = nominal
    rotation (the mesh phase integrated from the batch headers) + the published vibration."""
    import rerun as rr
    radius, depth = 1.0, 0.06
    outline = gear_outline(teeth, radius, depth)
    rec.log('gears/gear1', rr.LineStrips2D([outline], colors=JOINT_COLORS['gear1'], radii=0.01),
            static=True)
    rec.log('gears/gear2', rr.LineStrips2D([outline], colors=JOINT_COLORS['gear2'], radii=0.01),
            static=True)
    rec.log('gears/gear1/mark', rr.LineStrips2D([[[0, 0], [radius * 0.8, 0]]],
                                                colors=JOINT_COLORS['gear1'], radii=0.02),
            static=True)
    rec.log('gears/gear2/mark', rr.LineStrips2D([[[0, 0], [radius * 0.8, 0]]],
                                                colors=JOINT_COLORS['gear2'], radii=0.02),
            static=True)
    # nominal mesh phase [cycles] at every batch end, integrated with the trapezoid rule
    heads = np.array(data.batch_header) if data.batch_header else np.zeros((0, I.DTE_HEADER_SIZE))
    bt = np.array(data.batch_t)
    if heads.size:
        n = np.array([len(x) for x in data.dte_v], dtype=float)
        cycles = np.cumsum(0.5 * (heads[:, I.H_MESH_FREQUENCY] + heads[:, I.H_MESH_FREQUENCY_END])
                           * n * heads[:, I.H_DT])
        b = heads[:, I.H_HALF_BACKLASH]
        last_dte = np.array([v[-1] if len(v) else 0.0 for v in data.dte_v])
    else:
        cycles = b = last_dte = np.zeros(0)
    joint_t = np.array([t for t, _, _ in data.joints]) if data.joints else np.zeros(0)

    def vib(name, t):
        if joint_t.size == 0:
            return 0.0
        i = int(np.searchsorted(joint_t, t + 1e-12, side='right')) - 1
        if i < 0:
            return 0.0
        names, pos = data.joints[i][1], data.joints[i][2]
        return pos[names.index(name)] if name in names else 0.0

    frames = bt if bt.size else joint_t
    step = max(1, int(math.ceil(len(frames) / MAX_FRAMES)))
    shown = 0
    for i in range(0, len(frames), step):
        t = float(frames[i])
        rec.set_time(TIMELINE, duration=t)
        nominal = 2 * math.pi * float(cycles[i]) / teeth if cycles.size else 0.0
        a1 = nominal + vib('gear1', t)
        # gear 2 turns the other way; half a tooth offset so the teeth interlock
        a2 = -nominal - vib('gear2', t) + math.pi + math.pi / teeth
        rec.log('gears/gear1', rr.Transform3D(
            translation=[-radius * 1.0, 0.0, 0.0],
            rotation=rr.RotationAxisAngle(axis=[0, 0, 1], radians=a1)))
        rec.log('gears/gear2', rr.Transform3D(
            translation=[radius * 1.0, 0.0, 0.0],
            rotation=rr.RotationAxisAngle(axis=[0, 0, 1], radians=a2)))
        if b.size:
            x, half = float(last_dte[i]), float(b[i])
            state = 'contact' if x > half else ('back-side' if x < -half else 'gap')
            bar = 0.0 if half <= 0 else max(-2.0, min(2.0, x / half))
            rec.log('gears/mesh', rr.Points2D([[0.0, 0.0]], radii=0.08,
                                              colors=CONTACT_COLORS[state],
                                              labels=[f'{state}  DTE {x * 1e6:+.2f} um']))
            rec.log('gears/mesh/dte_bar', rr.LineStrips2D(
                [[[0.0, -1.3], [0.0, -1.3 + 0.4 * bar]]], colors=CONTACT_COLORS[state], radii=0.04))
        shown += 1
    counts['gears/frames'] = shown


# ------------------------------------------------------------------------------- main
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
    parser.add_argument('--max-dte-points', type=int, default=2_000_000,
                        help='log every k-th DTE sample so at most this many are logged '
                        '(0 = always full rate; default %(default)s)')
    parser.add_argument('--teeth', type=int, default=50, help='teeth per gear in the animation '
                        '(gear1_teeth; default %(default)s, Table 1)')
    parser.add_argument('--sim-namespace', default='', help='namespace of the recorded sim node')
    ns = parser.parse_args(args if args is not None else sys.argv[1:])

    import rerun as rr
    bag_path = Path(ns.bag)
    if not bag_path.exists():
        print(f'replay: {bag_path} does not exist', file=sys.stderr)
        return 2
    prefix = '/' + ns.sim_namespace.strip('/') if ns.sim_namespace.strip('/') else ''
    try:
        data = read_bag(bag_path, dte_topic=f'{prefix}/{I.DTE_BATCH}', ns=prefix)
    except BagError as exc:
        print(f'replay: {exc}', file=sys.stderr)
        return 2
    sweep_rows = read_sweep_csv(ns.sweep_csv) if ns.sweep_csv else None
    name = bag_path.stem if bag_path.is_file() else bag_path.name
    output = ns.output
    if output is None and not (ns.connect or ns.spawn):
        output = str((bag_path.parent if bag_path.is_file() else bag_path) / f'{name}.rrd')
    has_sweep = bool(data.odte or sweep_rows)
    heads = data.batch_header
    has_clutch = any(names for _, names, _ in data.engaged) or any(
        h[I.H_CLUTCH_IN_DISENGAGED] or h[I.H_CLUTCH_OUT_DISENGAGED] for h in heads)
    bp = blueprint(has_sweep, bool(data.batch_header or data.joints),
                   list(data.odte) or sweep_rows, has_clutch)
    rec = rr.RecordingStream(APP_ID, recording_id=name)
    rec.set_log_time_enabled(False)
    rec.set_log_tick_enabled(False)
    sinks = []
    if output:
        sinks.append(rr.FileSink(output))
    if ns.spawn:
        # the viewer listens on 127.0.0.1:9876 and we connect to it there
        rr.spawn(connect=False)
        sinks.append(rr.GrpcSink())
    elif ns.connect:
        sinks.append(rr.GrpcSink(ns.connect))
    rec.set_sinks(*sinks, default_blueprint=bp)
    counts = log_bag(rec, data, sweep_rows, ns.max_dte_points, ns.teeth)
    rec.flush()
    rec.disconnect()
    where = output or ns.connect or 'the spawned viewer'
    print(f'replay: {sum(data.topics.values())} messages from {name} -> {where}; '
          + ', '.join(f'{k} {v}' for k, v in counts.items()))
    return 0


if __name__ == '__main__':
    sys.exit(main())
