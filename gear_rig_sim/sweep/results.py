"""
The sweep's result files: one CSV schema with its writer, appender and reader.

The CSV has one row per point, in the order the sweep ran, with the columns of
:data:`CSV_COLUMNS`. Floats are written as ``repr(float(v))``, the shortest text that reads back
to the same double, so a CSV written by ``batch_sweep`` and one written row by row by
``sweep_node`` are byte-identical for the same sweep.
"""
from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

from ..model.metrics import STAT_FIELDS
from ..response.point import ANALYSIS_COLUMNS

CSV_COLUMNS = ('direction', 'point', 'mesh_frequency_hz', 'shaft_speed_rpm') + tuple(
    f for f in STAT_FIELDS if f != 'steps') + ('status',)
#: the columns of a sweep run with analysis: the classic ones, unchanged, then the analysis's
CSV_COLUMNS_WITH_ANALYSIS = CSV_COLUMNS + ANALYSIS_COLUMNS
#: columns that hold text; the others are numbers
TEXT_COLUMNS = ('direction', 'status', 'response_class')
#: integer columns (a fault row holds NaN in the counts)
INT_COLUMNS = ('point', 'clutch_in_disengage_events', 'clutch_out_disengage_events',
               'poincare_period')
#: numeric columns left empty where the value was not computed
EMPTY_WHEN_NAN = ('lyapunov_exponent_per_s',)


def columns(analysis: bool) -> tuple[str, ...]:
    return CSV_COLUMNS_WITH_ANALYSIS if analysis else CSV_COLUMNS


def format_value(v):
    # float(v): numpy 2 spells repr(np.float64(x)) 'np.float64(x)'; repr of a Python float is
    # the shortest text that reads back to the same double
    return repr(float(v)) if isinstance(v, float) else v


def _cell(k, v):
    if k in EMPTY_WHEN_NAN and isinstance(v, float) and v != v:
        return ''
    return format_value(v)


class CsvAppender:
    """The sweep CSV one row at a time, flushed per row: every completed point is on disk."""

    def __init__(self, path, columns=CSV_COLUMNS):
        self.path = Path(path)
        self._fh = open(self.path, 'w', newline='')
        self._w = csv.DictWriter(self._fh, fieldnames=columns, extrasaction='ignore')
        self._w.writeheader()
        self._fh.flush()

    def append(self, row: dict) -> None:
        self._w.writerow({k: _cell(k, v) for k, v in row.items()})
        self._fh.flush()

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def write_csv(rows: list[dict], path, columns=CSV_COLUMNS) -> None:
    """All rows at once (the same bytes as appending them one by one)."""
    with CsvAppender(path, columns) as out:
        for r in rows:
            out.append(r)


def read_csv(path) -> list[dict]:
    """Rows back as numbers (ints for counts, floats otherwise) and text."""
    out = []
    with open(path, newline='') as fh:
        for r in csv.DictReader(fh):
            row: dict[str, Any] = {}
            for k, v in r.items():
                if k in TEXT_COLUMNS:
                    row[k] = v
                elif k in INT_COLUMNS:
                    row[k] = float(v) if v in ('nan', '') else int(v)
                else:
                    row[k] = float(v) if v != '' else float('nan')
            out.append(row)
    return out


def summary_text(summary: dict) -> str:
    """
    Return a sweep summary as JSON text.

    The text written beside the CSV and published by sweep_node.
    """
    return json.dumps(summary, indent=2, default=float) + '\n'
