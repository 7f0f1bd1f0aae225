"""
One ROS sweep's state, made in one place, and the summary it ends with.

``sweep_node`` makes a :class:`SweepRun` when a sweep starts and keeps everything that belongs
to that sweep in it (the plan, the rows, the stream position, the settings to restore, the wall
times), so a new sweep can never see a stale value of the last one.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .settings import SweepConfig
from .stream import BatchStream
from ..response.point import class_counts
from .summary import format_bands, summarize
from .ticks import tick_plan

#: outcome -> exit code of sweep_node's main
EXIT_CODES = {'done': 0, 'failed': 1, 'bad_parameters': 2, 'stopped': 3, 'interrupted': 130}


@dataclass
class SweepRun:
    cfg: SweepConfig
    t0: float = field(default_factory=time.monotonic)
    rows: list = field(default_factory=list)
    plan: list = field(default_factory=list)
    stream: BatchStream | None = None
    rev_latest: int | None = None        # revision of the sweep's last accepted change
    current: dict = field(default_factory=dict)      # the sim's values as the sweep set them
    restore: dict | None = None          # the sim's own values, put back at the end
    model_values: dict | None = None
    teeth: int = 0
    tick_steps: int | None = None        # the sim's tick (live mode)
    point_walls: list = field(default_factory=list)
    stash: tuple | None = None           # (call, batches) of the point whose row is next
    t_swept: float | None = None         # wall time the first point started
    sim_ready: bool = False
    point_t0: float = 0.0
    model: object = None                 # the sim's GearPair, for the analysis
    side: list = field(default_factory=list)        # analysis side-file arrays per point

    @property
    def sim_steps(self) -> int:
        return self.stream.steps if self.stream is not None else 0

    def ticks(self) -> list[list[int]]:
        cfg = self.cfg
        if cfg.mode == 'stepped':
            return [list(t) for t in tick_plan(cfg.settle_steps, cfg.average_steps)]
        return [[self.tick_steps,
                 (cfg.settle_steps + cfg.average_steps) // (self.tick_steps or 1)]]

    def summary(self, outcome: str, error: str | None) -> dict:
        """
        Return the JSON summary of the sweep.

        The sweep's jumps, bands and peaks, how it ended, its inputs.
        """
        cfg, plan = self.cfg, self.plan
        out = summarize(list(self.rows))
        now = time.monotonic()
        dt = self.stream.dt if self.stream is not None else None
        out.update({
            'outcome': outcome, 'error': error, 'exit_code': EXIT_CODES[outcome],
            'csv': str(cfg.csv_path), 'rows': len(self.rows), 'planned_points': len(plan),
            'inputs': {
                'sim_node': cfg.sim_node,
                'sweep': {'grid_hz': ([min(f for _, f in plan), max(f for _, f in plan)]
                                      if plan else None),
                          'f_start': cfg.f_start, 'f_stop': cfg.f_stop,
                          'speed_unit': cfg.speed_unit, 'ratio': cfg.ratio,
                          'points': cfg.points, 'direction': cfg.direction,
                          'settle_steps': cfg.settle_steps,
                          'average_steps': cfg.average_steps},
                'sim_parameters': dict(cfg.sim_values),
                'model_values': self.model_values,
                'mode': cfg.mode,
                'tick_plan': self.ticks(),
                'analysis': cfg.analysis.as_dict() if cfg.analysis else None,
            },
            'timing': {'wall_time_s': round(now - self.t0, 3),
                       'setup_wall_s': (round(self.t_swept - self.t0, 3)
                                        if self.t_swept else None),
                       'sweep_wall_s': (round(now - self.t_swept, 3) if self.t_swept else None),
                       'point_wall_mean_s': (round(float(np.mean(self.point_walls)), 6)
                                             if self.point_walls else None),
                       'sim_steps': self.sim_steps,
                       'sim_time_s': self.sim_steps * (dt or 0.0)},
        })
        if cfg.analysis is not None:
            out['analysis'] = {'side_file': str(cfg.side_path), 'classes': class_counts(self.rows)}
        return out

    def report(self, outcome: str, summary: dict) -> str:
        """Return the one log line a finished sweep leaves."""
        cfg = self.cfg
        jumps = ', '.join(f'{d} {len(j)}' for d, j in summary['jumps'].items()) or 'none'
        return (f'sweep {outcome}: {len(self.rows)}/{len(self.plan)} points in '
                f'{summary["timing"]["wall_time_s"]:.1f} s wall ({cfg.csv_path}, '
                f'{cfg.json_path}); jumps: {jumps}; multi-valued bands: ' + format_bands(summary))
