"""
A continuation's result on disk: the per-orbit CSV, the special-points JSON, the diagram.

The CSV and the JSON are written and read back here.

Nothing here computes orbits; :func:`continuation.continue_branch` returns what these write, so
a Dask task can return the result and let the caller decide where it goes.
"""
from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from .branch import ContinuationResult

#: statistics shared with the sweep CSV, under the sweep's names
STAT_COLUMNS = ('odte_m', 'dte_rms_m', 'dte_mean_m', 'dte_min_m', 'dte_max_m',
                'separation_fraction', 'backside_contact_fraction',
                'clutch_in_disengaged_fraction', 'clutch_out_disengaged_fraction')


#: CSV columns that hold counts and flags (read back as ints; everything else is a float)
INT_COLUMNS = ('branch', 'point', 'period_multiple', 'stable', 'newton_iterations')
#: what the JSON carries of the result itself, so that :func:`read_result` can rebuild it
RESULT_KEYS = ('parameter', 'column', 'multiplier_count', 'free_rotation')


def csv_columns(result: ContinuationResult, state_names: Sequence[str]) -> list[str]:
    """Return the CSV header: fixed for a configuration (its multipliers, its free rotation)."""
    cols = [result.column, 'branch', 'point', 'period_multiple', *STAT_COLUMNS,
            'max_abs_multiplier', 'stable']
    for i in range(1, result.multiplier_count + 1):
        cols += [f'multiplier_{i}_re', f'multiplier_{i}_im']
    if result.free_rotation:
        cols.append('free_rotation_multiplier')
    cols += [f'state_{n}' for n in state_names]
    cols.append('newton_iterations')
    return cols


def _fmt(v):
    # repr of a Python float is the shortest text that reads back to the same double, as in
    # the sweep CSV (numpy 2 spells repr(np.float64) differently, hence float())
    if isinstance(v, (bool, np.bool_)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return repr(float(v))
    return v


def write_csv(result: ContinuationResult, path) -> None:
    names = result.inputs.get('reduced_coordinates', [])
    with open(path, 'w', newline='') as fh:
        w = csv.DictWriter(fh, fieldnames=csv_columns(result, names), extrasaction='ignore')
        w.writeheader()
        for r in result.rows:
            w.writerow({k: _fmt(v) for k, v in r.items()})


def _jsonable(v):
    if isinstance(v, dict):
        return {k: _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, (np.bool_,)):
        return bool(v)
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        f = float(v)
        return f if math.isfinite(f) else None
    return v


def summary(result: ContinuationResult, extra_inputs: dict | None = None) -> dict:
    return _jsonable({**{k: getattr(result, k) for k in RESULT_KEYS},
                      'special_points': result.special_points,
                      'stop_reason': result.stop_reason,
                      'branches': result.branches,
                      'fault': result.fault,
                      'rows': len(result.rows),
                      'inputs': {**result.inputs, **(extra_inputs or {})}})


def write_json(result: ContinuationResult, path, extra_inputs: dict | None = None) -> None:
    with open(path, 'w') as fh:
        json.dump(summary(result, extra_inputs), fh, indent=2)
        fh.write('\n')


def read_result(csv_path, json_path) -> ContinuationResult:
    """Read a result back from its CSV and JSON (numbers as floats, counts and flags as ints)."""
    with open(csv_path, newline='') as fh:
        rows = [{k: (int(v) if k in INT_COLUMNS else float(v)) for k, v in r.items()}
                for r in csv.DictReader(fh)]
    js = json.loads(Path(json_path).read_text())
    missing = [k for k in (*RESULT_KEYS, 'special_points', 'stop_reason', 'branches', 'inputs')
               if k not in js]
    if missing:
        raise ValueError(f'{json_path}: not a continuation result as written here '
                         f'(no {", ".join(missing)})')
    return ContinuationResult(rows=rows, special_points=js['special_points'],
                              stop_reason=js['stop_reason'], branches=js['branches'],
                              fault=js.get('fault'), inputs=js['inputs'],
                              **{k: js[k] for k in RESULT_KEYS})


def branch_series(rows: Iterable[dict], column: str | None = None, branch: int | None = None):
    """
    Return the (parameter, odte, stable mask) arrays of the rows, in branch order.

    They are what a Rerun logger or a plot needs. ``column`` defaults to the rows' parameter
    column (the first key).
    """
    rows = [r for r in rows if branch is None or r['branch'] == branch]
    if not rows:
        return np.empty(0), np.empty(0), np.empty(0, dtype=bool)
    col = column or next(iter(rows[0]))
    return (np.array([r[col] for r in rows], dtype=float),
            np.array([r['odte_m'] for r in rows], dtype=float),
            np.array([bool(r['stable']) for r in rows]))


_MARKERS = {'fold': ('o', 'tab:red'), 'turning_point': ('o', 'tab:pink'),
            'branch_point': ('P', 'tab:brown'), 'period_doubling': ('s', 'tab:purple'),
            'neimark_sacker': ('D', 'tab:green'), 'grazing': ('x', 'black')}


def plot(result: ContinuationResult, path, sweep_rows: list[dict] | None = None,
         title: str | None = None) -> None:
    """
    Plot ODTE against the parameter to ``path``.

    Stable solid, unstable dashed, special points marked, and the up/down points of a sweep
    (rows of ``sweep.read_csv``) when given.
    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 5), dpi=110)
    if sweep_rows:
        for d, mk, c in (('up', '^', 'tab:orange'), ('down', 'v', 'tab:cyan')):
            pts = [r for r in sweep_rows if r.get('direction') == d
                   and r.get('status', 'ok') == 'ok']
            if pts:
                ax.plot([r['mesh_frequency_hz'] for r in pts], [r['odte_m'] for r in pts],
                        mk, ms=4, color=c, alpha=0.7, label=f'sweep {d}', zorder=1)
    colours = ['tab:blue', 'tab:purple', 'tab:olive', 'tab:gray']
    labelled = set()
    for b in sorted({r['branch'] for r in result.rows}):
        x, y, st = branch_series(result.rows, result.column, b)
        n = next(r['period_multiple'] for r in result.rows if r['branch'] == b)
        c = colours[b % len(colours)]
        # split into runs of equal stability; neighbouring runs share their end point
        start = 0
        for i in range(1, len(x) + 1):
            if i == len(x) or st[i] != st[start]:
                sl = slice(start, min(i + 1, len(x)))
                lab = f'branch {b} (period {n}T), {"stable" if st[start] else "unstable"}'
                ax.plot(x[sl], y[sl], '-' if st[start] else '--', color=c, lw=1.4,
                        label=None if lab in labelled else lab, zorder=2)
                labelled.add(lab)
                start = i
    for sp in result.special_points:
        mk, c = _MARKERS.get(sp['kind'], ('*', 'k'))
        lab = sp['kind'] + (f' {sp["edge"]}' if sp['kind'] == 'grazing' else '')
        ax.plot(sp[result.column], sp['odte_m'], mk, color=c, ms=7, mfc='none', mew=1.5,
                label=None if lab in labelled else lab, zorder=3)
        labelled.add(lab)
    ax.set_xlabel('mesh frequency (Hz)' if result.column == 'mesh_frequency_hz'
                  else result.column)
    ax.set_ylabel('ODTE (m), eq. 8 at the sweep dt')
    ax.set_title(title or f'Periodic orbits against {result.parameter}')
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc='best')
    fig.tight_layout()
    fig.savefig(path, format='png')
    plt.close(fig)


def write_all(result: ContinuationResult, csv_path: Path, json_path: Path, png_path: Path | None,
              sweep_rows: list[dict] | None = None, extra_inputs: dict | None = None) -> None:
    write_csv(result, csv_path)
    write_json(result, json_path, extra_inputs)
    if png_path is not None:
        plot(result, png_path, sweep_rows)
