"""
The rig's two 2D pictures in Rerun: the gears turning with the mesh state, and ODTE vs fm.

:class:`GearAnimation` draws ``/gears/...`` from the dte_batch headers and the published
vibration angles; :func:`sweep_picture` draws ``/sweep/plot/...`` from the ODTE points. Both
write to a :class:`~gear_rig_sim.viz.rerun_map.Streams` and are used by
:class:`~gear_rig_sim.viz.rerun_map.RigMap`.
"""
from __future__ import annotations

import math

import numpy as np

from ..common import interface as ifc
from .rerun_layout import CONTACT_COLORS, DIRECTION_COLORS, JOINT_COLORS, TIMELINE, \
    sweep_geometry

#: vibration angles kept for the animation to look up (the most recent ones)
ANGLE_HISTORY = 20000


def gear_outline(teeth: int, radius: float, depth: float) -> np.ndarray:
    """Return a closed polyline of a spur gear (trapezoidal teeth), centred on the origin."""
    pts = []
    step = 2 * math.pi / teeth
    for k in range(teeth):
        a0 = step * k
        for frac, r in ((0.0, radius - depth), (0.15, radius - depth), (0.3, radius + depth),
                        (0.55, radius + depth), (0.7, radius - depth)):
            a = a0 + frac * step
            pts.append((r * math.cos(a), r * math.sin(a)))
    pts.append(pts[0])
    return np.array(pts, dtype=np.float32)


class GearAnimation:
    """
    Two equal gears (the paper's Table 1) meshing at the origin, and the mesh state there.

    A gear's angle is its nominal rotation (the mesh phase integrated from the batch headers)
    plus the published vibration angle; the state carried between calls is that phase and the
    recent vibration angles.
    """

    def __init__(self, streams, teeth: int = 50, radius: float = 1.0):
        import rerun as rr
        self.rr = rr
        self.out = streams
        self.teeth = max(1, int(teeth))
        self.radius = radius
        self.drawn = False
        self._cycles = 0.0
        self._joint_t = np.zeros(0)
        self._joint_v = np.zeros((0, 2))

    def angles(self, t, gear1, gear2) -> None:
        """Remember the vibration angles of gear 1 and gear 2 at the stamps ``t`` [s]."""
        t = np.asarray(t, dtype=float)
        self._joint_t = np.concatenate([self._joint_t, t])[-ANGLE_HISTORY:]
        self._joint_v = np.concatenate([self._joint_v, np.c_[gear1, gear2]])[-ANGLE_HISTORY:]

    def outlines(self) -> None:
        """Draw the two gears (static: the frames only turn them)."""
        rr = self.rr
        outline = gear_outline(self.teeth, self.radius, 0.06)
        for g in ('gear1', 'gear2'):
            self.out.log(f'gears/{g}', rr.LineStrips2D([outline], colors=JOINT_COLORS[g],
                                                       radii=0.01), static=True)
            self.out.log(f'gears/{g}/mark', rr.LineStrips2D(
                [[[0, 0], [self.radius * 0.8, 0]]], colors=JOINT_COLORS[g], radii=0.02),
                static=True)
        self.drawn = True

    def set_teeth(self, teeth: int) -> None:
        """Set the teeth per gear (redrawn if the gears are already shown)."""
        teeth = max(1, int(teeth))
        if teeth != self.teeth:
            self.teeth = teeth
            if self.drawn:
                self.outlines()

    def frames(self, heads, n, bt, last_dte, max_frames) -> int:
        """
        Log one frame per batch (at most ``max_frames``, evenly thinned); return the frames.

        ``heads`` are the batches' headers, ``n`` their sample counts, ``bt`` the times of
        their last samples and ``last_dte`` their last DTE values.
        """
        rr = self.rr
        if not self.drawn:
            self.outlines()
        # nominal mesh phase [cycles] at every batch end, integrated with the trapezoid rule
        cycles = self._cycles + np.cumsum(
            0.5 * (heads[:, ifc.H_MESH_FREQUENCY] + heads[:, ifc.H_MESH_FREQUENCY_END])
            * n * heads[:, ifc.H_DT])
        self._cycles = float(cycles[-1])
        b = heads[:, ifc.H_HALF_BACKLASH]
        step = 1 if not max_frames else max(1, int(math.ceil(len(bt) / max_frames)))
        sel = np.arange(0, len(bt), step)
        t = bt[sel]
        teeth = self.teeth
        vib = np.zeros((t.size, 2))
        if self._joint_t.size:               # the latest published angles at or before t
            j = np.searchsorted(self._joint_t, t + 1e-12, side='right') - 1
            vib = np.where((j >= 0)[:, None], self._joint_v[np.maximum(j, 0)], 0.0)
        nominal = 2 * math.pi * np.mod(cycles[sel], teeth) / teeth
        a1 = nominal + vib[:, 0]
        # gear 2 turns the other way; half a tooth offset so the teeth interlock
        a2 = -nominal - vib[:, 1] + math.pi + math.pi / teeth
        x, half = last_dte[sel], b[sel]
        state = np.where(x > half, 'contact', np.where(x < -half, 'back-side', 'gap'))
        bar = np.where(half > 0, np.clip(x / np.where(half > 0, half, 1.0), -2.0, 2.0), 0.0)
        colors = np.array([CONTACT_COLORS[s] for s in state], dtype=np.uint8).reshape(-1, 3)
        index = [rr.TimeColumn(TIMELINE, duration=t)]
        count = t.size
        for g, sign, angle in (('gear1', -1.0, a1), ('gear2', 1.0, a2)):
            self.out.send_columns(f'gears/{g}', index, rr.Transform3D.columns(
                translation=np.tile([sign * self.radius, 0.0, 0.0], (count, 1)),
                rotation_axis_angle=[rr.RotationAxisAngle(axis=[0, 0, 1], radians=float(a))
                                     for a in angle]))
        self.out.send_columns('gears/mesh', index, rr.Points2D.columns(
            positions=np.zeros((count, 2)), radii=np.full(count, 0.08), colors=colors,
            labels=[f'{s}  DTE {v * 1e6:+.2f} um' for s, v in zip(state, x)]))
        self.out.send_columns('gears/mesh/dte_bar', index, rr.LineStrips2D.columns(
            strips=[np.array([[0.0, -1.3], [0.0, -1.3 + 0.4 * v]]) for v in bar],
            colors=colors, radii=np.full(count, 0.04)))
        return int(count)


def sweep_picture(out, rows) -> dict:
    """
    Draw ODTE against mesh frequency, both branches (static, redrawn with every new point).

    x is the mesh frequency [kHz], y = -ODTE scaled so the plot is about 3:2 (2D views have y
    pointing down, so a larger ODTE is drawn higher). Returns the points drawn per direction.
    """
    import rerun as rr
    x0, width, omax, scale = sweep_geometry(rows)
    fmin, fmax = x0 * 1000.0, (x0 + width) * 1000.0
    grey = (120, 120, 120)
    out.log('sweep/plot/axes', rr.LineStrips2D(
        [[[x0, 0.0], [x0 + width, 0.0]], [[x0, 0.0], [x0, omax * scale]]],
        colors=grey, radii=width * 0.002), static=True)
    ticks = np.linspace(fmin, fmax, 3)
    out.log('sweep/plot/x_ticks', rr.Points2D(
        np.c_[ticks / 1000.0, np.zeros_like(ticks)], radii=width * 0.004,
        labels=[f'{v:.0f} Hz' for v in ticks], colors=grey), static=True)
    yt = np.linspace(0.0, omax, 3)[1:]
    out.log('sweep/plot/y_ticks', rr.Points2D(
        np.c_[np.full_like(yt, x0), yt * scale], radii=width * 0.004,
        labels=[f'ODTE {v * 1e6:.3g} um' for v in yt], colors=grey), static=True)
    drawn = {}
    for direction, color in DIRECTION_COLORS.items():
        pts = sorted((r[2], r[3]) for r in rows if r[1] == direction and math.isfinite(r[3]))
        if not pts:
            continue
        xy = np.array([(fx / 1000.0, oy * scale) for fx, oy in pts])
        out.log(f'sweep/plot/{direction}', rr.LineStrips2D(
            [xy], colors=color, radii=width * 0.002, labels=[f'{direction} sweep']),
            static=True)
        out.log(f'sweep/plot/{direction}_points', rr.Points2D(
            xy, colors=color, radii=width * 0.004), static=True)
        drawn[direction] = len(pts)
    return drawn
