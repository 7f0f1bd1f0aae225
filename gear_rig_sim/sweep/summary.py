"""
Jumps.

Multi-valued bands and peaks of a swept ODTE curve (shared by batch_sweep, sweep_node and the paper
study).
"""
from __future__ import annotations

import numpy as np

#: Neighbouring points whose ODTE differs by more than this factor are a jump.
JUMP_RATIO = 1.5
#: The branches differ where their ODTE differs by more than this fraction of the smaller.
BAND_TOLERANCE = 0.2


def branch(rows, direction, key='odte_m'):
    """(frequencies, values) of one direction, in the order the sweep ran."""
    pts = [r for r in rows if r['direction'] == direction and r.get('status', 'ok') == 'ok']
    return (np.array([r['mesh_frequency_hz'] for r in pts]),
            np.array([r[key] for r in pts]))


def find_jumps(freqs, values, ratio=JUMP_RATIO):
    """
    Return the jumps between neighbouring points, in sweep order.

    As dicts with from/to frequency and ratio.
    """
    jumps = []
    for i in range(1, len(values)):
        a, b = values[i - 1], values[i]
        if a > 0 and b > 0:
            q = b / a
            if q > ratio or q < 1.0 / ratio:
                jumps.append({'from_hz': float(freqs[i - 1]), 'to_hz': float(freqs[i]),
                              'odte_before_m': float(a), 'odte_after_m': float(b),
                              'ratio': float(q), 'kind': 'up' if q > 1 else 'down'})
    return jumps


def runs_of(freqs, mask) -> list[list[float]]:
    """Contiguous runs [lo, hi] of the frequencies (sorted) where mask is true."""
    out, cur = [], None
    for f, m in zip(freqs, mask):
        if m:
            cur = [float(f), float(f)] if cur is None else [cur[0], float(f)]
        elif cur is not None:
            out.append(cur)
            cur = None
    if cur is not None:
        out.append(cur)
    return out


def multivalued_bands(rows, tolerance=BAND_TOLERANCE, key='odte_m'):
    """
    Contiguous runs of grid points where the up and down branches differ by more than.

    ``tolerance`` (relative to the smaller): a list of [lo, hi] in Hz, lowest first.
    """
    fu, vu = branch(rows, 'up', key)
    fd, vd = branch(rows, 'down', key)
    down = {round(f, 6): v for f, v in zip(fd, vd)}
    freqs, differ = [], []
    for f, v in sorted(zip(fu, vu)):
        w = down.get(round(f, 6))
        if w is None:
            continue
        lo = min(v, w)
        freqs.append(f)
        differ.append(lo > 0 and abs(v - w) / lo > tolerance)
    return runs_of(freqs, differ)


def multivalued_band(rows, tolerance=BAND_TOLERANCE, key='odte_m'):
    """Return the envelope [lowest, highest] Hz of :func:`multivalued_bands`, or None."""
    bands = multivalued_bands(rows, tolerance, key)
    return [bands[0][0], bands[-1][1]] if bands else None


def summarize(rows, jump_ratio=JUMP_RATIO, band_tolerance=BAND_TOLERANCE) -> dict:
    """Return the sweep summary: jumps per direction, multi-valued band, each branch's peak."""
    out = {'jump_ratio_threshold': jump_ratio, 'band_tolerance': band_tolerance,
           'points': len(rows), 'jumps': {}, 'peaks': {}}
    for d in ('up', 'down'):
        f, v = branch(rows, d)
        if len(f) == 0:
            continue
        out['jumps'][d] = find_jumps(f, v, jump_ratio)
        i = int(np.argmax(v))
        out['peaks'][d] = {'mesh_frequency_hz': float(f[i]), 'odte_m': float(v[i])}
    out['multivalued_bands_hz'] = multivalued_bands(rows, band_tolerance)
    out['multivalued_band_hz'] = multivalued_band(rows, band_tolerance)
    out['faults'] = [r['status'] for r in rows if r.get('status', 'ok') != 'ok']
    return out


def format_bands(summary) -> str:
    """Return the multi-valued bands of a summary as text, e.g. ``1030-1149, 1270-2217 Hz``."""
    bands = summary.get('multivalued_bands_hz') or []
    return ', '.join(f'{lo:.0f}-{hi:.0f}' for lo, hi in bands) + ' Hz' if bands else 'none'
