"""
The analysis side file: full spectra and Poincare sections of a sweep, one row per point (.npz).

The CSV holds four amplitudes a point; the side file holds what the figures need. Per point i:

* ``spectrum_amplitude_m[i, :spectrum_bins[i]]``: the single-sided DTE amplitude spectrum up to
  ``spectrum_max_order`` mesh orders, as float32 (7 significant digits; the CSV keeps the exact
  float64 order amplitudes). Bin k is at ``k * spectrum_resolution_hz[i]`` Hz; rows are
  NaN-padded to the longest, because the resolution depends on how many whole shaft
  revolutions fit in the window.
* ``poincare_dte_m[i, :poincare_points[i]]`` and ``poincare_dte_rate_m_per_s``: the section's DTE
  and DTE rate at every strobe (the discarded first part included, see ``settings``).
* the point's ``direction``, ``point``, ``mesh_frequency_hz`` and the analysis columns.

``settings_json`` holds the :class:`~gear_rig_sim.response.point.AnalysisSettings`, the
model's gear1_teeth and dt and a format version, so a reader needs nothing else.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

FORMAT_VERSION = 1


def side_file_path(csv_path) -> Path:
    """Return the side file of a sweep CSV: ``<stem>_spectra.npz`` beside it."""
    csv_path = Path(csv_path)
    return csv_path.with_name(csv_path.stem + '_spectra.npz')


def _pad(arrays, dtype) -> tuple[np.ndarray, np.ndarray]:
    n = np.array([len(a) for a in arrays], dtype=np.int64)
    out = np.full((len(arrays), int(n.max()) if len(n) and n.max() > 0 else 0), np.nan,
                  dtype=dtype)
    for i, a in enumerate(arrays):
        out[i, :len(a)] = a
    return out, n


def write_side_file(path, rows: list[dict], side: list[dict], settings, gear1_teeth: int,
                    dt: float) -> Path:
    """
    Write the side file for ``rows`` and ``side``.

    ``rows`` are sweep rows with the analysis columns, ``side`` the per-point arrays of
    :func:`~gear_rig_sim.response.point.analyse_point`.
    """
    if len(rows) != len(side):
        raise ValueError(f'{len(rows)} rows but {len(side)} side entries')
    path = Path(path)
    spec, bins = _pad([s['spectrum_amplitude_m'] for s in side], np.float32)
    pd, npts = _pad([s['poincare_dte_m'] for s in side], np.float64)
    pr, _ = _pad([s['poincare_dte_rate_m_per_s'] for s in side], np.float64)
    meta = {'format_version': FORMAT_VERSION, 'gear1_teeth': int(gear1_teeth), 'dt_s': float(dt),
            'settings': settings.as_dict() if hasattr(settings, 'as_dict') else dict(settings)}
    # through a file object: savez appends .npz to a path that does not end in it
    with open(path, 'wb') as fh:
        np.savez_compressed(
            fh,
            direction=np.array([r['direction'] for r in rows], dtype='U8'),
            point=np.array([r['point'] for r in rows], dtype=np.int64),
            mesh_frequency_hz=np.array([r['mesh_frequency_hz'] for r in rows], dtype=float),
            response_class=np.array([r.get('response_class', '') for r in rows], dtype='U16'),
            poincare_period=np.array([r.get('poincare_period', 0) for r in rows], dtype=np.int64),
            lyapunov_exponent_per_s=np.array([r.get('lyapunov_exponent_per_s', np.nan)
                                              for r in rows], dtype=float),
            spectrum_amplitude_m=spec, spectrum_bins=bins,
            spectrum_resolution_hz=np.array([s['spectrum_resolution_hz'] for s in side], float),
            spectrum_span_s=np.array([s['spectrum_span_s'] for s in side], float),
            poincare_dte_m=pd, poincare_dte_rate_m_per_s=pr, poincare_points=npts,
            poincare_step_s=np.array([s['poincare_step_s'] for s in side], float),
            settings_json=np.array(json.dumps(meta)))
    return path


@dataclass(frozen=True)
class SideFile:
    """A side file read back; the arrays as stored, plus per-point accessors."""

    arrays: dict
    meta: dict

    def __len__(self) -> int:
        return len(self.arrays['point'])

    def __getitem__(self, key: str) -> np.ndarray:
        return self.arrays[key]

    @property
    def settings(self) -> dict:
        return self.meta['settings']

    def spectrum(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """(frequency Hz, amplitude m) of point i."""
        n = int(self.arrays['spectrum_bins'][i])
        amp = self.arrays['spectrum_amplitude_m'][i, :n].astype(float)
        return np.arange(n) * self.arrays['spectrum_resolution_hz'][i], amp

    def orders(self, i: int) -> np.ndarray:
        """Mesh orders of point i's bins."""
        return self.spectrum(i)[0] / self.arrays['mesh_frequency_hz'][i]

    def section(self, i: int, classified_only: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """
        (DTE m, DTE rate m/s) at the strobes of point i.

        ``classified_only`` drops the discarded first part.
        """
        n = int(self.arrays['poincare_points'][i])
        start = int(self.settings['poincare_discard_fraction'] * n) if classified_only else 0
        return (self.arrays['poincare_dte_m'][i, start:n],
                self.arrays['poincare_dte_rate_m_per_s'][i, start:n])


def read_side_file(path) -> SideFile:
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files if k != 'settings_json'}
        meta = json.loads(str(z['settings_json']))
    if meta.get('format_version') != FORMAT_VERSION:
        raise ValueError(f'{path}: side file format {meta.get("format_version")!r}, '
                         f'this reader knows {FORMAT_VERSION}')
    return SideFile(arrays, meta)
