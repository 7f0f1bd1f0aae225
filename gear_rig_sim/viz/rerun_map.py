"""
The one mapping from the rig's messages to Rerun entities.

``replay`` (a bag, after the fact) and ``live_view`` (the running rig) both log through
:class:`RigMap`, so the live view and the replay of the same run have the same entities, styles
and layout (:mod:`gear_rig_sim.viz.rerun_layout`: the blueprint; the gears and the ODTE picture
are :mod:`gear_rig_sim.viz.rerun_pictures`). Nothing here imports rclpy: it takes serialized CDR
bytes (read with :mod:`gear_rig_sim.common.cdr`) or decoded values, and writes to
:class:`Streams`, one or more ``rerun.RecordingStream`` that receive the same calls.

Timeline ``sim_time`` (a duration: sim time from 0), plus ``mesh_frequency_hz`` (a sequence,
the ODTE points only). Entities:

``/dte/dte``                  every integration step's DTE [m] (or every k-th, or the min and max
                              of every k steps: ``/events/view`` says which)
``/dte/backlash_pos|neg``     +b and -b from the dte_batch header
``/dte/mesh_state``           DTE as published on ``mesh_state`` (tick rate)
``/clutch/engaged/<name>``    1 engaged / 0 disengaged (``clutch_engaged``)
``/clutch/disengaged_fraction/<in|out>``  share of each tick's steps disengaged (dte_batch)
``/angles/<joint>``           the vibration angles of ``joint_states`` [rad]
``/mesh_frequency``           from the dte_batch header [Hz]
``/sweep/odte/<up|down>``     ODTE per sweep point [m]; ``/sweep/plot/...`` the 2D picture
``/gears/...``                the two gears turning and the mesh state at the pitch point
``/events/sim``               re-initialisations (a change of ``H_EPOCH``: reset or a
                              clutch_config change) and parameter revisions; the DTE, angle and
                              clutch series are cleared there, so a curve breaks instead of
                              joining two states
``/events/parameters``        every accepted parameter change: name, old, new
``/events/view``              what the view does to the data (DTE decimation, lost batches)
``/parameters``               the sim's parameters in force, a markdown table

With a sweep's side file, ``replay`` adds ``/spectrum/...`` and ``/events/sweep``
(:mod:`gear_rig_sim.viz.spectra_map`).
"""
from __future__ import annotations

import math
import struct

import numpy as np

from ..common import interface as ifc
from ..common.cdr import joint_state_fields, split_dte_batch, split_dte_bundle
from .rerun_layout import (APP_ID, DIRECTION_COLORS, DTE_COLOR, EVENTS, FREQ_TIMELINE,
                           JOINT_COLORS, PARAMETERS, TIMELINE, blueprint)
from .rerun_pictures import GearAnimation, sweep_picture

#: what replay and live_view take from here (the blueprint and the app id are re-exported)
__all__ = ['APP_ID', 'RigMap', 'Streams', 'blueprint', 'format_value', 'minmax_bins',
           'odte_row', 'odte_rows_from_bytes', 'parameter_changes', 'parameter_value',
           'stride_for']


# ------------------------------------------------------------------------------- streams
class Streams:
    """
    Make the same calls to several recording streams (a file and a viewer, say).

    Static logs and the blueprint are kept, so a stream added later (a viewer that came back)
    gets them first and shows the styles and layout. Column data is built once and sent to
    every stream.
    """

    def __init__(self, *recs):
        self.recs = list(recs)
        self._static: dict = {}
        self._blueprint = None

    def add(self, rec) -> None:
        if self._blueprint is not None:
            rec.send_blueprint(self._blueprint, make_active=True, make_default=True)
        for (entity, _), archetypes in self._static.items():
            rec.log(entity, *archetypes, static=True)
        self.recs.append(rec)

    def remove(self, rec) -> None:
        if rec in self.recs:
            self.recs.remove(rec)

    def blueprint(self, bp) -> None:
        self._blueprint = bp
        for rec in self.recs:
            rec.send_blueprint(bp, make_active=True, make_default=True)

    def log(self, entity: str, *archetypes, static: bool = False) -> None:
        if static:
            key = (entity, tuple(type(a).__name__ for a in archetypes))
            self._static[key] = archetypes
        for rec in self.recs:
            rec.log(entity, *archetypes, static=static)

    def send_columns(self, entity: str, indexes, columns) -> None:
        indexes, columns = list(indexes), list(columns)
        for rec in self.recs:
            rec.send_columns(entity, indexes=indexes, columns=columns)

    def set_time(self, timeline: str, **kwargs) -> None:
        for rec in self.recs:
            rec.set_time(timeline, **kwargs)


# ------------------------------------------------------------------------------- decimation
def stride_for(total: int, max_points: int) -> int:
    """Return k so that every k-th of ``total`` samples is at most ``max_points`` (0: no limit)."""
    if max_points <= 0 or total <= max_points:
        return 1
    return int(math.ceil(total / max_points))


def minmax_bins(t: np.ndarray, v: np.ndarray, k: int):
    """
    Return the min and the max of every k consecutive samples, each at its own time.

    They come in time order, so peaks survive the decimation; k = 1 returns the input.
    """
    if k <= 1 or v.size <= 2:
        return t, v
    nb = v.size // k
    parts_t, parts_v = [], []
    if nb:
        block = v[:nb * k].reshape(nb, k)
        base = np.arange(nb) * k
        lo = base + np.argmin(block, axis=1)
        hi = base + np.argmax(block, axis=1)
        idx = np.sort(np.stack([lo, hi], axis=1), axis=1).ravel()
        parts_t.append(t[idx])
        parts_v.append(v[idx])
    if v.size > nb * k:                     # the rest, one more bin
        rest = v[nb * k:]
        idx = np.sort(np.array([np.argmin(rest), np.argmax(rest)])) + nb * k
        parts_t.append(t[idx])
        parts_v.append(v[idx])
    return np.concatenate(parts_t), np.concatenate(parts_v)


def format_value(v) -> str:
    if isinstance(v, float):
        return f'{v:.6g}'
    if isinstance(v, str):
        return repr(v)
    return str(v)


# ------------------------------------------------------------------------------- the map
class RigMap:
    """
    Log the rig's messages into ``streams``; call in sim-time order per topic.

    State carried between calls (so it works for one big call from a bag and for many small
    calls from the live rig): the last epoch and revision, which series are styled, the sweep
    points, the parameter table, and in :attr:`gears` the nominal gear phase and the recent
    vibration angles.
    """

    def __init__(self, streams: Streams, teeth: int = 50, node: str = ''):
        import rerun as rr
        self.rr = rr
        self.out = streams
        self.gears = GearAnimation(streams, teeth)
        self.node = node
        self.counts: dict[str, int] = {}
        self._styled: set = set()
        self._epoch = None
        self._revision = None
        self._sequence = None
        self._clutch_cols: set = set()
        self._odte: list = []
        self.params: dict = {}
        self._reinit_reason = None
        self.last_time = 0.0
        self.lost_batches = 0
        #: a note per call on missing batches (replay); live_view reports them once a second
        self.gap_notes = True
        self.samples_in = 0
        self.has_clutch = False
        self.has_sweep = False
        self.has_gears = False

    # --- helpers ---
    def _count(self, entity, n):
        self.counts[entity] = self.counts.get(entity, 0) + int(n)

    def _style(self, entity, style):
        if entity not in self._styled:
            self._styled.add(entity)
            self.out.log(entity, style, static=True)

    def series(self, entity, t, v, name, color=None, width=None, visible=None, points=False,
               aggregation=None, extra_index=None):
        rr = self.rr
        t = np.asarray(t, dtype=np.float64)
        v = np.asarray(v, dtype=np.float64)
        if t.size == 0:
            return
        if entity not in self._styled:
            if points:
                style = rr.SeriesPoints(names=name, colors=color, marker_sizes=width,
                                        visible_series=visible)
            else:
                style = rr.SeriesLines(names=name, colors=color, widths=width,
                                       visible_series=visible, aggregation_policy=aggregation)
            self._style(entity, style)
        indexes = [rr.TimeColumn(TIMELINE, duration=t)]
        if extra_index is not None:
            indexes.append(extra_index)
        self.out.send_columns(entity, indexes=indexes, columns=rr.Scalars.columns(scalars=v))
        self._count(entity, t.size)
        self.last_time = max(self.last_time, float(t[-1]))

    def text(self, entity, t, text, level='INFO'):
        self.out.set_time(TIMELINE, duration=float(t))
        self.out.log(f'{EVENTS}/{entity}', self.rr.TextLog(text, level=level))
        self._count(f'{EVENTS}/{entity}', 1)

    def _break(self, t, entities):
        """Break the series at ``t`` (Rerun's plots draw a Clear as a gap)."""
        self.out.set_time(TIMELINE, duration=float(t))
        clear = self.rr.Clear(recursive=False)
        for e in entities:
            if e in self._styled:
                self.out.log(e, clear)

    # --- DTE batches ---
    def dte_batch_bytes(self, raws, bundles: bool = False, **kwargs):
        """
        :meth:`dte_batches` from serialized dte_batch messages (malformed ones skipped).

        With ``bundles`` the messages are ``dte_bundle``: each holds several batches.
        """
        heads, samples = [], []
        for raw in raws:
            try:
                parts = split_dte_bundle(raw) if bundles else [split_dte_batch(raw)]
            except (ValueError, IndexError, struct.error):
                continue
            for h, s in parts:
                if h.size >= ifc.DTE_HEADER_SIZE:
                    heads.append(h[:ifc.DTE_HEADER_SIZE])
                    samples.append(s)
        return self.dte_batches(heads, samples, **kwargs)

    def dte_batches(self, heads, samples, stride: int = 1, minmax: int = 1,
                    max_frames: int | None = None) -> int:
        """
        Log DTE, backlash, mesh frequency, clutch fractions, events and gear frames of batches.

        ``stride`` logs every k-th sample, ``minmax`` the min and max of every k samples;
        ``max_frames`` thins the gear animation (None: one frame per batch). Returns the DTE
        points logged.
        """
        if not heads:
            return 0
        heads = np.asarray(heads, dtype=np.float64).reshape(-1, ifc.DTE_HEADER_SIZE)
        n = np.array([len(s) for s in samples], dtype=float)
        dt = heads[:, ifc.H_DT]
        t0 = heads[:, ifc.H_FIRST_TIME]
        bt = t0 + dt * np.maximum(n - 1, 0)
        self._events(heads, t0, bt)
        self.samples_in += int(n.sum())
        # sample j of batch i is at t0[i] + j dt[i]: one vectorised pass, not one per batch
        counts = n.astype(np.int64)
        first = np.repeat(np.cumsum(counts) - counts, counts)
        t = np.repeat(t0, counts) + np.repeat(dt, counts) * (np.arange(first.size) - first)
        v = np.concatenate([np.asarray(s, dtype=np.float64) for s in samples])
        if stride > 1:
            t, v = t[::stride], v[::stride]
            name = f'DTE (every {stride}th step)'
        elif minmax > 1:
            t, v = minmax_bins(t, v, minmax)
            name = 'DTE'
        else:
            name = 'DTE'
        # zoomed out, the viewer draws the min-max envelope of the samples it merges, so the
        # oscillation stays visible instead of averaging away
        self.series('dte/dte', t, v, name, DTE_COLOR, 1.0, aggregation='minmax')
        b = heads[:, ifc.H_HALF_BACKLASH]
        self.series('dte/backlash_pos', bt, b, '+b', (150, 150, 150), 0.5)
        # -b starts hidden (click it in the legend): it would squash the DTE to a flat line
        self.series('dte/backlash_neg', bt, -b, '-b', (150, 150, 150), 0.5, visible=False)
        self.series('mesh_frequency', bt, heads[:, ifc.H_MESH_FREQUENCY_END], 'mesh frequency',
                    (90, 90, 200))
        nn = np.where(n == 0, 1.0, n)
        for col, cname in ((ifc.H_CLUTCH_IN_DISENGAGED, 'in'),
                           (ifc.H_CLUTCH_OUT_DISENGAGED, 'out')):
            if cname in self._clutch_cols or np.any(heads[:, col]):
                self._clutch_cols.add(cname)
                self.has_clutch = True
                self.series(f'clutch/disengaged_fraction/{cname}', bt, heads[:, col] / nn,
                            f'clutch_{cname} disengaged fraction')
        last = np.array([s[-1] if len(s) else h[ifc.H_DTE_BEFORE]
                         for s, h in zip(samples, heads)])
        self.has_gears = True
        self._count('gears/frames', self.gears.frames(heads, n, bt, last, max_frames))
        return int(t.size)

    def _events(self, heads, t0, bt):
        seq = heads[:, ifc.H_SEQUENCE]
        epoch = heads[:, ifc.H_EPOCH]
        rev = heads[:, ifc.H_REVISION]
        prev_seq = np.concatenate([[self._sequence if self._sequence is not None else seq[0] - 1],
                                   seq[:-1]])
        gaps = seq - prev_seq - 1
        where = np.nonzero(gaps > 0)[0]
        if where.size:
            lost = int(gaps[where].sum())
            self.lost_batches += lost
            if self.gap_notes:
                self.text('view', t0[where[0]], f'{lost} dte_batch messages missing in '
                          f'{where.size} gap(s), the first before tick {int(seq[where[0]])}',
                          'WARN')
        prev_epoch = np.concatenate([[self._epoch if self._epoch is not None else epoch[0]],
                                     epoch[:-1]])
        for i in np.nonzero(epoch != prev_epoch)[0]:
            at = t0[i] - 0.5 * heads[i, ifc.H_DT]
            self._break(at, ['dte/dte', 'dte/mesh_state']
                        + [f'angles/{j}' for j in ifc.JOINT_NAMES]
                        + [e for e in self._styled if e.startswith('clutch/')])
            reason = self._reinit_reason or 'reset or clutch_config change'
            self._reinit_reason = None
            jump = int(epoch[i] - prev_epoch[i])
            times = f', {jump} re-initialisations' if jump > 1 else ''
            self.text('sim', at, f're-initialised to static equilibrium ({reason}{times}): '
                      f'epoch {int(epoch[i])} from tick {int(seq[i])}', 'WARN')
        prev_rev = np.concatenate([[self._revision if self._revision is not None else rev[0]],
                                   rev[:-1]])
        for i in np.nonzero(rev != prev_rev)[0]:
            self.text('sim', t0[i], f'parameter revision {int(rev[i])} in effect from tick '
                      f'{int(seq[i])}')
        self._sequence, self._epoch, self._revision = seq[-1], epoch[-1], rev[-1]

    # --- state topics ---
    def _by_name(self, prefix, stamps, names, values, label, colors=None):
        by = {}
        for t, nm, vals in zip(stamps, names, values):
            for name, x in zip(nm, vals):
                by.setdefault(name, ([], []))
                by[name][0].append(t)
                by[name][1].append(x)
        for name, (t, x) in by.items():
            self.series(f'{prefix}/{name}', t, x, label.format(name),
                        (colors or {}).get(name))
        return by

    def joints(self, stamps, names, positions):
        """``joint_states``: stamps [s], per message the names and positions."""
        by = self._by_name('angles', stamps, names, positions, '{} [rad]', JOINT_COLORS)
        if 'gear1' in by or 'gear2' in by:
            t = np.asarray(by.get('gear1', by.get('gear2'))[0], dtype=float)
            g1 = by.get('gear1', ([], [0.0] * t.size))[1]
            g2 = by.get('gear2', ([], [0.0] * t.size))[1]
            self.gears.angles(t, g1, g2)

    def engaged(self, stamps, names, positions):
        """``clutch_engaged``: 1 engaged / 0 disengaged per clutch."""
        by = self._by_name('clutch/engaged', stamps, names, positions, '{} engaged')
        if by:
            self.has_clutch = True

    def mesh_state(self, stamps, dte):
        # points, not a line: at tick rate (or decimated in fast mode) the DTE is aliased
        self.series('dte/mesh_state', stamps, dte, 'DTE on mesh_state (tick rate)',
                    (200, 60, 160), 3.0, points=True)

    def joint_state_bytes(self, kind: str, raws):
        """``joint_states``, ``mesh_state`` or ``clutch_engaged`` from serialized messages."""
        stamps, names, pos = [], [], []
        for raw in raws:
            try:
                st, nm, p, _, _ = joint_state_fields(raw)
            except ValueError:
                continue
            stamps.append(st * 1e-9)
            names.append(nm)
            pos.append(p)
        if not stamps:
            return
        if kind == ifc.JOINT_STATES:
            self.joints(stamps, names, pos)
        elif kind == ifc.CLUTCH_ENGAGED:
            self.engaged(stamps, names, pos)
        elif kind == ifc.MESH_STATE:
            keep = [i for i, p in enumerate(pos) if len(p)]
            self.mesh_state([stamps[i] for i in keep], [pos[i][0] for i in keep])

    # --- sweep ---
    def odte(self, rows) -> None:
        """Log new ODTE points (t, direction, fm, odte): the series; redraw the picture."""
        rr = self.rr
        rows = list(rows)
        if not rows:
            return
        self.has_sweep = True
        self._odte.extend(rows)
        for direction, color in DIRECTION_COLORS.items():
            pts = [(t, f, o) for t, d, f, o in rows if d == direction]
            if not pts:
                continue
            a = np.array(pts)
            self.series(f'sweep/odte/{direction}', a[:, 0], a[:, 2], f'ODTE {direction}',
                        color, 3.0, points=True,
                        extra_index=rr.TimeColumn(FREQ_TIMELINE,
                                                  sequence=np.round(a[:, 1]).astype(int)))
        for direction, n in sweep_picture(self.out, self._odte).items():
            self.counts[f'sweep/plot/{direction}'] = n

    # --- gears ---
    @property
    def teeth(self) -> int:
        return self.gears.teeth

    def set_teeth(self, teeth: int) -> None:
        """Set the teeth per gear of the animation (redrawn if it is already shown)."""
        self.gears.set_teeth(teeth)

    # --- parameters ---
    def parameter_values(self, t, values: dict) -> None:
        """Show the parameters in force (a full read of the sim's parameters) as the table."""
        self.params.update(values)
        self._table(t)

    def parameter_event(self, t, changes) -> None:
        """Log an accepted parameter change of the sim: ``changes`` = [(name, new value)]."""
        lines = []
        for name, new in changes:
            old = self.params.get(name)
            if old == new and name in self.params:
                continue
            self.params[name] = new
            lines.append(f'{name}: {format_value(old) if old is not None else "?"} -> '
                         f'{format_value(new)}')
            if name == 'clutch_config':
                self._reinit_reason = f'clutch_config changed to {new}'
        if lines:
            self.text('parameters', t, '; '.join(lines))
            self._table(t)

    def _table(self, t):
        if not self.params:
            return
        rows = '\n'.join(f'| `{k}` | `{format_value(v)}` |'
                         for k, v in sorted(self.params.items()))
        title = f'**{self.node}** parameters in force' if self.node else 'parameters in force'
        md = f'{title} (sim time {t:.3f} s)\n\n| parameter | value |\n|---|---|\n{rows}\n'
        self.out.set_time(TIMELINE, duration=float(t))
        self.out.log(PARAMETERS, self.rr.TextDocument(md, media_type=self.rr.MediaType.MARKDOWN))
        self._count(PARAMETERS, 1)

    def refresh(self, t) -> None:
        """Log again what a viewer that connects late needs beyond the static data."""
        self._table(t)

    # --- notes about the view itself ---
    def note(self, t, text, level='INFO') -> None:
        self.text('view', t, text, level)


def parameter_value(v):
    """Return the Python value of an rcl_interfaces/ParameterValue (rclpy or mcap-decoded)."""
    kind = int(v.type)
    fields = {1: 'bool_value', 2: 'integer_value', 3: 'double_value', 4: 'string_value',
              5: 'byte_array_value', 6: 'bool_array_value', 7: 'integer_array_value',
              8: 'double_array_value', 9: 'string_array_value'}
    if kind not in fields:
        return None
    x = getattr(v, fields[kind])
    return list(x) if kind >= 5 else x


def parameter_changes(event, node: str):
    """[(name, value)] of a ParameterEvent if it is from ``node`` (fully qualified), else None."""
    if event.node != node:
        return None
    return [(p.name, parameter_value(p.value))
            for p in list(event.new_parameters) + list(event.changed_parameters)]


def odte_row(t, names, position, velocity):
    """
    Return (t, direction, fm, odte) of a ``sweep/odte`` JointState, or None.

    The sweep node names the point ``<direction>...``, position[0] is the ODTE [m], velocity[0]
    the mesh frequency.
    """
    if not len(names) or not len(position) or not len(velocity):
        return None
    direction = 'down' if 'down' in names[0] else 'up'
    return (float(t), direction, float(velocity[0]), float(position[0]))


def odte_rows_from_bytes(raws) -> list:
    """:func:`odte_row` of serialized ``sweep/odte`` messages (malformed ones skipped)."""
    rows = []
    for raw in raws:
        try:
            stamp, names, position, velocity, _ = joint_state_fields(raw)
        except ValueError:
            continue
        row = odte_row(stamp * 1e-9, names, position, velocity)
        if row is not None:
            rows.append(row)
    return rows
