"""
A sweep's order spectra in Rerun: the spectrum of every point, and each direction's waterfall.

The input is the side file that ``batch_sweep`` and ``sweep_node`` write next to the sweep CSV
(``<stem>_spectra.npz``, :mod:`gear_rig_sim.response.sidefile`). ``replay`` logs it through
:class:`SpectraMap` into the same recording as the rest of the run. Entities:

``/spectrum/dte``                 the DTE order spectrum of the point at the time cursor: a
                                  ``BarChart`` of the single-sided amplitude [m] over mesh
                                  orders (the abscissa), one bar per bin of the side file, as
                                  wide as its resolution, orange up and blue down; logged at
                                  the point's time. The DC bin (the mean DTE) is left out
``/spectrum/waterfall/<up|down>`` a ``Tensor`` (point by ascending mesh frequency, shaft order
                                  0..Z*spectrum_max_order) of the amplitude in dB re 1 um, the
                                  largest bin within half a shaft order of each order; static
``/events/sweep``                 per point at its time: direction, index, mesh frequency and
                                  the response class

A bar chart, not one Scalars series per order: the bins of a point are its own (the resolution
is 1/L shaft order, with L the whole revolutions that fit in the window, so it changes from
point to point), a spectrum has hundreds to thousands of bins, and the question at a point is
its whole spectrum. The bar chart view shows the one logged last at or before the cursor.
"""
from __future__ import annotations

import math
import zipfile
import zlib
from pathlib import Path

import numpy as np

from ..response.sidefile import SideFile, read_side_file
from .rerun_layout import DIRECTION_COLORS, EVENTS, SPECTRUM, TIMELINE, WATERFALL

DB_REF_M = 1e-6           # 0 dB = 1 um, as batch_sweep's waterfall PNG
DB_RANGE = 100.0          # the colour scale spans the top 100 dB, as the PNG
#: the arrays of the side file that the spectra need
SPECTRA_KEYS = ('direction', 'point', 'mesh_frequency_hz', 'response_class',
                'spectrum_amplitude_m', 'spectrum_bins', 'spectrum_resolution_hz')


class SpectraError(Exception):
    """A side file that cannot be shown: the reason, for one line naming the file."""


def load_spectra(path) -> SideFile:
    """
    Read and check a side file; raise :class:`SpectraError` with the reason if it is unusable.

    Missing, unreadable, not an ``.npz`` written by ``write_side_file``, of another format
    version, or with arrays that do not fit together.
    """
    path = Path(path)
    try:
        with open(path, 'rb') as fh:
            if not zipfile.is_zipfile(fh):
                raise SpectraError('not an .npz file (no zip archive: cut short, or another '
                                   'format)')
        side = read_side_file(path)
    except FileNotFoundError:
        raise SpectraError('no such file') from None
    except IsADirectoryError:
        raise SpectraError('is a directory') from None
    except OSError as exc:
        raise SpectraError(exc.strerror or str(exc)) from None
    except (ValueError, KeyError, TypeError, AttributeError, EOFError, zipfile.BadZipFile,
            zlib.error) as exc:
        text = ' '.join(str(exc).replace(str(path), '').split()).strip(': ')
        raise SpectraError(f'not a readable side file ({type(exc).__name__}: {text[:120]})'
                           ) from None
    why = side_file_problem(side)
    if why:
        raise SpectraError(why)
    return side


def side_file_problem(side: SideFile) -> str | None:
    """Return why the arrays of ``side`` do not make a sweep's spectra (None if they do)."""
    missing = [k for k in SPECTRA_KEYS if k not in side.arrays]
    if missing:
        return f'not a side file of a sweep (no {", ".join(missing)})'
    n = len(side)
    amp, bins = side['spectrum_amplitude_m'], side['spectrum_bins']
    if n == 0:
        return 'holds no points'
    if amp.ndim != 2 or amp.shape[0] != n:
        return f'spectrum_amplitude_m has the shape {amp.shape} for {n} points'
    for key in SPECTRA_KEYS[:4] + SPECTRA_KEYS[5:]:
        if side[key].shape != (n,):
            return f'{key} has the shape {side[key].shape} for {n} points'
    if np.any(bins < 0) or np.any(bins > amp.shape[1]):
        return f'spectrum_bins outside 0..{amp.shape[1]}'
    used = bins > 0
    fm, res = side['mesh_frequency_hz'], side['spectrum_resolution_hz']
    if not np.all(np.isfinite(fm) & (fm > 0)):
        return 'a mesh frequency that is not a positive number'
    if not np.all(np.isfinite(res[used]) & (res[used] > 0)):
        return 'a spectrum resolution that is not a positive number'
    teeth = side.meta.get('gear1_teeth')
    if not isinstance(teeth, int) or teeth < 1:
        return f'gear1_teeth {teeth!r} in its settings'
    if not isinstance(side.meta.get('settings'), dict):
        return 'no analysis settings in settings_json'
    return None


def point_times(side: SideFile, rows) -> tuple[list, int]:
    """
    Return the time of every point of ``side`` (None where unknown) and how many matched.

    ``rows`` are the ODTE points the replay logs, (t, direction, fm, odte): from the bag's
    ``/sweep/odte`` (t: the sim time at the end of the point's window) or from ``--sweep-csv``
    (t: the row's index). A point of the side file takes the time of the row with its
    direction and mesh frequency, in order; without rows the point's index is its time, as for
    the CSV's points.
    """
    if not rows:
        return [float(i) for i in range(len(side))], len(side)
    waiting: dict = {}
    for t, direction, fm, _ in rows:
        waiting.setdefault((direction, round(float(fm), 6)), []).append(float(t))
    times = []
    for d, fm in zip(side['direction'], side['mesh_frequency_hz']):
        queue = waiting.get((str(d), round(float(fm), 6)))
        times.append(queue.pop(0) if queue else None)
    return times, sum(t is not None for t in times)


def waterfall_directions(side: SideFile) -> tuple:
    """Return the sweep directions that have a waterfall (points with a spectrum)."""
    have = {str(d) for d, b in zip(side['direction'], side['spectrum_bins']) if b > 1}
    return tuple(d for d in DIRECTION_COLORS if d in have)


class SpectraMap:
    """Log the spectra of a side file into ``streams`` (a :class:`~.rerun_map.Streams`)."""

    def __init__(self, streams, side: SideFile):
        import rerun as rr
        self.rr = rr
        self.out = streams
        self.side = side
        self.teeth = int(side.meta['gear1_teeth'])
        self.max_order = float(side.settings.get('spectrum_max_order', 4.0))
        self.counts: dict[str, int] = {}

    def directions(self) -> tuple:
        return waterfall_directions(self.side)

    def bars(self, i: int):
        """Return (mesh orders, amplitudes [m], widths in orders) of point i, DC left out."""
        f, amp = self.side.spectrum(i)
        fm = float(self.side['mesh_frequency_hz'][i])
        width = float(self.side['spectrum_resolution_hz'][i]) / fm
        return f[1:] / fm, amp[1:], np.full(max(f.size - 1, 0), width, dtype=np.float32)

    def point_spectra(self, times) -> int:
        """Log every point's bar chart and event line at its time (None: not shown)."""
        rr = self.rr
        side = self.side
        logged = 0
        for i, t in enumerate(times):
            if t is None:
                continue
            direction = str(side['direction'][i])
            self.out.set_time(TIMELINE, duration=float(t))
            self.out.log(f'{EVENTS}/sweep', rr.TextLog(self.describe(i)))
            orders, amp, widths = self.bars(i)
            if amp.size == 0:
                continue
            self.out.log(SPECTRUM, rr.BarChart(amp, abscissa=orders, widths=widths,
                                               color=DIRECTION_COLORS.get(direction)))
            logged += 1
        self.counts[SPECTRUM] = logged
        self.counts[f'{EVENTS}/sweep'] = sum(t is not None for t in times)
        return logged

    def describe(self, i: int) -> str:
        """Return the event line of point i: direction, index, mesh frequency and class."""
        side = self.side
        text = (f'{side["direction"][i]} point {int(side["point"][i])}: '
                f'{float(side["mesh_frequency_hz"][i]):.2f} Hz, '
                f'{side["response_class"][i] or "no class"}')
        lam = side.arrays.get('lyapunov_exponent_per_s')
        if lam is not None and math.isfinite(float(lam[i])):
            text += f', largest Lyapunov exponent {float(lam[i]):.4g} 1/s'
        return text

    def waterfall_db(self) -> dict:
        """
        Return {direction: (dB array (points, shaft orders), mesh frequencies)} and the range.

        Column k holds shaft order k (mesh order k/Z): the largest amplitude of the bins within
        half a shaft order of it. The mean (column 0), cells without a bin and everything below
        the top - DB_RANGE are at that floor, so every value is finite.
        """
        side = self.side
        cols = int(math.floor(self.max_order * self.teeth + 1e-9)) + 1
        fm_all = side['mesh_frequency_hz']
        out = {}
        for d in self.directions():
            idx = sorted((i for i in range(len(side)) if str(side['direction'][i]) == d
                          and side['spectrum_bins'][i] > 1), key=lambda i: fm_all[i])
            z = np.zeros((len(idx), cols))
            for row, i in enumerate(idx):
                f, a = side.spectrum(i)
                # cell k is [k - 1/2, k + 1/2) shaft orders (a half order goes up, whatever
                # the rounding of f / fm)
                cell = np.floor(f / fm_all[i] * self.teeth + 0.5 + 1e-9).astype(np.int64)
                keep = (cell >= 1) & (cell < cols) & np.isfinite(a)
                np.maximum.at(z[row], cell[keep], a[keep])
            out[d] = (z, fm_all[idx])
        peaks = [z.max() for z, _ in out.values() if z.size]
        top = 20.0 * math.log10(max(max(peaks, default=0.0), 1e-300) / DB_REF_M)
        floor = top - DB_RANGE
        db = {}
        for d, (z, fm) in out.items():
            with np.errstate(divide='ignore'):
                level = 20.0 * np.log10(z / DB_REF_M)
            db[d] = (np.maximum(np.where(z > 0, level, floor), floor).astype(np.float32), fm)
        return db, (floor, top)

    def waterfalls(self) -> dict:
        """Log the waterfall of each direction once (static); return their shapes."""
        rr = self.rr
        db, value_range = self.waterfall_db()
        shapes = {}
        for d, (level, fm) in db.items():
            dims = (f'mesh frequency {fm.min():.0f}..{fm.max():.0f} Hz ({fm.size} points)',
                    f'shaft order 0..{level.shape[1] - 1} '
                    f'(mesh order 0..{(level.shape[1] - 1) / self.teeth:g})')
            tensor = rr.Tensor(level, dim_names=dims, value_range=value_range)
            self.out.log(f'{WATERFALL}/{d}', tensor, static=True)
            shapes[d] = level.shape
            self.counts[f'{WATERFALL}/{d}'] = int(level.shape[0])
        return shapes
