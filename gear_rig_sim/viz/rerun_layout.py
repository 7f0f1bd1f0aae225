"""
The look of the rig in Rerun: timelines, entity roots, colours and the one blueprint.

:mod:`gear_rig_sim.viz.rerun_map` (the rig's messages), :mod:`gear_rig_sim.viz.rerun_pictures`
(the gears and the ODTE picture) and :mod:`gear_rig_sim.viz.spectra_map` (a sweep's order
spectra) log what this module lays out, for ``replay`` and ``live_view`` alike.
"""
from __future__ import annotations

import numpy as np

APP_ID = 'gear_rig_sim'
TIMELINE = 'sim_time'
FREQ_TIMELINE = 'mesh_frequency_hz'
UP_COLOR = (230, 90, 40)
DOWN_COLOR = (40, 120, 230)
DIRECTION_COLORS = {'up': UP_COLOR, 'down': DOWN_COLOR}
CONTACT_COLORS = {'contact': (60, 180, 75), 'gap': (245, 165, 35), 'back-side': (220, 40, 40)}
JOINT_COLORS = {'driver': (120, 120, 120), 'gear1': (230, 90, 40), 'gear2': (40, 120, 230),
                'load': (60, 160, 60)}
DTE_COLOR = (0, 200, 220)
EVENTS = 'events'
PARAMETERS = 'parameters'
#: the order spectrum of the point at the time cursor (a bar chart over mesh orders)
SPECTRUM = 'spectrum/dte'
#: the waterfall of one sweep direction: ``spectrum/waterfall/<up|down>`` (a tensor in dB)
WATERFALL = 'spectrum/waterfall'


def sweep_geometry(rows):
    """
    Return (x0, width, omax, scale) of the 2D ODTE picture.

    x is the mesh frequency [kHz] from x0, y = -ODTE * scale (2D views have y pointing down);
    the picture is about 3:2.
    """
    f = np.array([r[2] for r in rows])
    o = np.array([r[3] for r in rows])
    fmin, fmax = float(f.min()), float(f.max())
    omax = float(np.nanmax(o)) if np.isfinite(o).any() and np.nanmax(o) > 0 else 1.0
    width = max(fmax - fmin, 1.0) / 1000.0
    return fmin / 1000.0, width, omax, -(width / 1.5) / omax


def _spectra_views(rrb, directions):
    """Build the bar chart of the current point and one waterfall view per direction."""
    import rerun as rr
    views = [rrb.BarChartView(origin=f'/{SPECTRUM}',
                              name='DTE order spectrum of the point [m] vs mesh order')]
    for d in directions:
        # the tensor is (point by ascending mesh frequency, shaft order): points to the right,
        # orders upwards, as in batch_sweep's waterfall PNG
        views.append(rrb.TensorView(
            origin=f'/{WATERFALL}/{d}',
            name=f'Waterfall {d} [dB re 1 um]: order vs mesh frequency',
            slice_selection=rrb.TensorSliceSelection(
                width=rr.TensorDimensionSelection(dimension=0, invert=False),
                height=rr.TensorDimensionSelection(dimension=1, invert=True)),
            scalar_mapping=rrb.TensorScalarMapping(colormap='viridis', mag_filter='nearest'),
            view_fit='fill'))
    return views


def blueprint(has_sweep: bool, has_gears: bool, sweep_rows=None, has_clutch: bool = True,
              spectra_directions=(), play_state=None):
    """
    Lay out replay and live_view: time series left, sweep, gears and text right.

    ``spectra_directions`` (the directions of a side file's waterfalls, replay only) adds a
    third column with the order spectrum of the current point and the waterfalls.
    ``play_state`` ('playing', 'paused', 'following'; None: the viewer's choice) is where the
    time cursor starts.
    """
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
    right.append(rrb.Tabs(rrb.TextLogView(origin=f'/{EVENTS}', name='Events'),
                          rrb.TextDocumentView(origin=f'/{PARAMETERS}', name='Parameters')))
    columns = [rrb.Vertical(*left), rrb.Vertical(*right)]
    shares = [3, 2]
    if spectra_directions:
        columns.append(rrb.Vertical(*_spectra_views(rrb, spectra_directions)))
        shares = [3, 2, 2]
    return rrb.Blueprint(
        rrb.Horizontal(*columns, column_shares=shares),
        rrb.BlueprintPanel(state='collapsed'), rrb.SelectionPanel(state='collapsed'),
        rrb.TimePanel(timeline=TIMELINE, state='collapsed', play_state=play_state))
