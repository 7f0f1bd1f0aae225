"""sweep_node: the rig operator. Speed sweeps of ``sim_node`` through its public ROS interface.

The node never imports the sim. It talks to it only the way another process on another host
would: rclpy's parameter client (the sim's ``set_parameters_atomically`` / ``get_parameters``
services, the ones behind ``ros2 param``), the sim's ``~/pause`` and ``~/step`` and ``~/reset``
(std_srvs/Trigger), and its ``dte_batch`` topic. ``docs/sweep.md`` is the user's guide.

Exactness. The sim is paused and stepped, so that every window starts and ends on a tick
boundary that the sweep chose:

* Before the first point the sweep sets the sim parameters and the first point's
  ``mesh_frequency`` and calls ``~/reset``: static equilibrium at phase 0 at that frequency,
  which is where :func:`gear_rig_sim.model.sweep.run_sweep` starts.
* The average window is always exactly one tick (``steps_per_tick = average_steps``). The settle
  window is ``settle_steps // average_steps`` ticks of the same length plus, if needed, one tick
  of the remainder. A tick's ``dte_batch`` header carries the kernel's own accumulator for that
  tick (clutch counters, theta sums, counted from a fresh ``init_accumulator`` at the tick start,
  just as ``Rig.measure`` starts a window); its samples give the DTE sums, rebuilt in the
  kernel's summation order by :func:`gear_rig_sim.model.metrics.accumulate_samples`. The
  integration itself does not depend on how the steps are cut into ticks. Hence every column is
  bit-for-bit what ``batch_sweep`` writes for the same grid.
* Every batch is checked: consecutive ``H_SEQUENCE`` and ``H_FIRST_STEP``, ``H_DTE_BEFORE``
  equal to the previous batch's last sample, the commanded mesh frequency at the tick's start and
  end, the revision of the sweep's last parameter change (one change per atomic set), the epoch
  of the sweep's reset and the sample count. Anything else fails the point loudly.

``mode: live`` instead sweeps a playing sim (real time, for watching): each point is measured
from the first tick that carries the new revision, the windows are whole ticks of the sim's own
length, and the results differ slightly from ``batch_sweep`` (``docs/sweep.md`` says why).

Result topics (relative to this node's namespace; layouts below):

``sweep/odte`` (sensor_msgs/JointState)
    one message per point: name ``['odte_up']`` or ``['odte_down']``, position ``[ODTE m]``,
    velocity ``[mesh frequency Hz]``; stamped with the sim time at the end of the point's
    average window.
``sweep/point`` (std_msgs/Float64MultiArray)
    one message per point: the numeric CSV columns (``POINT_FIELDS``, the order of
    ``sweep.CSV_COLUMNS`` without ``status``), with direction +1 up / -1 down; indices ``P_*``.
    ``layout.dim[0]`` is ``('sweep_point', POINT_SIZE, POINT_SIZE)``. A numerical-fault point
    holds NaN statistics.
``sweep/summary`` (std_msgs/String, transient local)
    the JSON summary (also written next to the CSV) when a sweep ends, however it ends.
``/diagnostics`` (diagnostic_msgs/DiagnosticArray)
    ``<node>: sweep``: state, percentage, point, frequency, last ODTE.

Services: ``~/start`` and ``~/stop`` (std_srvs/Trigger). Exit codes of ``main``: 0 the sweep
completed, 1 it failed (rejected parameter, lost batch, timeout, vanished sim, numerical fault),
2 bad sweep parameters, 3 stopped through ``~/stop``, 130 interrupted by a signal.
"""
from __future__ import annotations

import collections
import json
import math
import os
import re
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType, SetParametersResult)
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.exceptions import ParameterUninitializedException
from rclpy._rclpy_pybind11 import RCLError
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy)
from rclpy.task import Future
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, String
from std_srvs.srv import Trigger

from ..common import interface as I
from ..model import kernel as K
from ..common.cdr import split_dte_batch
from ..common.files import atomic_write_text
from ..sweep.summary import format_bands, summarize
from ..model.metrics import accumulate_samples, from_accumulator
from ..model.params import (BY_NAME, CLUTCH_CONFIGS, EXCITATIONS, MODEL_PARAMETERS,
                           ParameterError, parse_assignment)
from ..sweep.grid import DIRECTIONS, sweep_plan
from ..sweep.results import CSV_COLUMNS

# --- result topics ---
ODTE_TOPIC = 'sweep/odte'
POINT_TOPIC = 'sweep/point'
SUMMARY_TOPIC = 'sweep/summary'
SRV_START = '~/start'
SRV_STOP = '~/stop'

# --- sweep/point layout: the numeric CSV columns, in CSV order ---
POINT_FIELDS = tuple(c for c in CSV_COLUMNS if c != 'status')
P_DIRECTION = 0                     # +1 up, -1 down
P_POINT = 1                         # index in the sweep (0-based, the CSV's `point`)
P_MESH_FREQUENCY = 2                # [Hz]
P_SHAFT_SPEED = 3                   # [rpm]
P_ODTE = 4                          # eq. (8) [m]
P_DTE_RMS = 5                       # [m]
P_DTE_MEAN = 6                      # [m]
P_DTE_MIN = 7                       # [m]
P_DTE_MAX = 8                       # [m]
P_BACKSIDE_FRACTION = 9
P_SEPARATION_FRACTION = 10
P_CLUTCH_IN_DISENGAGED_FRACTION = 11
P_CLUTCH_OUT_DISENGAGED_FRACTION = 12
P_CLUTCH_IN_EVENTS = 13
P_CLUTCH_OUT_EVENTS = 14
P_GEAR1_DISPLACEMENT = 15           # mean theta1 over the window [rad]
P_GEAR2_DISPLACEMENT = 16           # mean theta2 over the window [rad]
POINT_SIZE = 17

#: Parameters of the sim that the sweep itself commands; sim_parameters may not name them.
SWEEP_OWNED = {
    'mesh_frequency': 'set by the sweep grid (f_start, f_stop, ratio)',
    'speed_ramp_rate': 'the sweep steps the speed (it sets 0 and restores the old value)',
    'steps_per_tick': 'the sweep sizes ticks to its windows',
    'step_ticks': 'the sweep sets it for every ~/step call',
    'paused': 'the sweep pauses the sim (and restores the old value)',
    'real_time_factor': 'the sweep sets 0 while it steps (and restores the old value)',
}
#: At most this many ticks per ~/step call (the sim's dte_batch history is 1000 deep).
MAX_CALL_TICKS = 500
#: Largest tick the sim accepts (its steps_per_tick maximum).
MAX_TICK_STEPS = int(BY_NAME['steps_per_tick'].maximum)
#: Wall period of the watchdog that also wakes the executor for the sweep's waits.
WATCHDOG_S = 0.1
#: How long the sim's graph entities may be missing before the sim counts as vanished.
VANISH_GRACE_S = 1.0

#: Sim parameters the sweep changes on its own account, restored when it ends.
#: real_time_factor 0 only thins the sim's state topics while it is stepped (paused).
RESTORED = ('paused', 'steps_per_tick', 'step_ticks', 'speed_ramp_rate', 'real_time_factor')

EXIT_CODES = {'done': 0, 'failed': 1, 'bad_parameters': 2, 'stopped': 3, 'interrupted': 130}
SPEED_UNITS = ('hz', 'rpm')
MODES = ('stepped', 'live')


# ---------------------------------------------------------------------------- planning
def tick_plan(settle_steps: int, average_steps: int) -> list[tuple[int, int]]:
    """(steps_per_tick, ticks) segments of one point; its last tick is the average window.

    The average window is one tick of ``average_steps``; the settle window is as many ticks of
    the same length as fit, plus one tick of the remainder.
    """
    q, r = divmod(settle_steps, average_steps)
    segs: list[list[int]] = []
    if q:
        segs.append([average_steps, q])
    if r:
        segs.append([r, 1])
    if segs and segs[-1][0] == average_steps:
        segs[-1][1] += 1
    else:
        segs.append([average_steps, 1])
    calls = []
    for steps, ticks in segs:
        while ticks > 0:
            k = min(ticks, MAX_CALL_TICKS)
            calls.append((steps, k))
            ticks -= k
    return calls


@dataclass
class SweepConfig:
    """Validated sweep settings (the node's parameters)."""
    sim_node: str
    f_start: float
    f_stop: float
    ratio: float
    points: int
    speed_unit: str
    direction: str
    settle_steps: int
    average_steps: int
    sim_values: dict = field(default_factory=dict)     # what is set on the sim before the sweep
    sim_parameters: list = field(default_factory=list)
    output_dir: str = '.'
    output_name: str = 'sweep'
    point_timeout: float = 60.0
    sim_timeout: float = 30.0
    mode: str = 'stepped'

    @property
    def csv_path(self) -> Path:
        return Path(self.output_dir) / f'{self.output_name}.csv'

    @property
    def json_path(self) -> Path:
        return Path(self.output_dir) / f'{self.output_name}.json'

    def plan(self, teeth: int) -> list[tuple[str, float]]:
        scale = teeth / 60.0 if self.speed_unit == 'rpm' else 1.0
        return sweep_plan(self.f_start * scale, self.f_stop * scale, self.ratio, self.direction)


def resolve_node_name(name: str, namespace: str) -> str:
    name = name.strip().rstrip('/')
    if not name:
        raise ParameterError('sim_node', 'is empty')
    if not name.startswith('/'):
        name = namespace.rstrip('/') + '/' + name
    if not re.fullmatch(r'(/[A-Za-z_][A-Za-z0-9_]*)+', name):
        raise ParameterError('sim_node', f'{name!r} is not a valid node name')
    return name


def make_config(get, namespace: str = '/') -> SweepConfig:
    """Check the sweep parameters (``get(name)`` returns a value); raise ParameterError."""
    f_start, f_stop = float(get('f_start')), float(get('f_stop'))
    for name, v in (('f_start', f_start), ('f_stop', f_stop)):
        if not (math.isfinite(v) and v > 0):
            raise ParameterError(name, f'{v:g} must be a finite number > 0')
    if not f_start < f_stop:
        raise ParameterError('f_start', f'{f_start:g} must be below f_stop = {f_stop:g}')
    points = int(get('points'))
    if points == 1 or points < 0:
        raise ParameterError('points', f'{points} must be 0 (use ratio) or >= 2')
    ratio = float(get('ratio'))
    if points >= 2:
        ratio = (f_stop / f_start) ** (1.0 / (points - 1))
    elif not (math.isfinite(ratio) and ratio > 1.0):
        raise ParameterError('ratio', f'{ratio:g} must be > 1')
    unit = get('speed_unit')
    if unit not in SPEED_UNITS:
        raise ParameterError('speed_unit', f'{unit!r} is not one of {", ".join(SPEED_UNITS)}')
    direction = get('direction')
    if direction not in DIRECTIONS:
        raise ParameterError('direction', f'{direction!r} is not one of {", ".join(DIRECTIONS)}')
    plan = sweep_plan(f_start, f_stop, ratio, direction)
    if points >= 2 and len(plan) != points * (2 if direction == 'updown' else 1):
        raise ParameterError('points', f'{points} points do not make a grid here')
    settle, average = int(get('settle_steps')), int(get('average_steps'))
    if settle < 0:
        raise ParameterError('settle_steps', f'{settle} must be >= 0')
    if not 1 <= average <= MAX_TICK_STEPS:
        raise ParameterError('average_steps', f'{average} must be in [1, {MAX_TICK_STEPS}] '
                             '(the window is one tick of the sim)')
    sim_values: dict = {}
    texts = [t for t in get('sim_parameters') if t.strip()]
    for text in texts:
        try:
            name, value = parse_assignment(text)
        except ParameterError as exc:
            raise ParameterError('sim_parameters', f'{text!r}: {exc}') from None
        if name in SWEEP_OWNED:
            raise ParameterError('sim_parameters', f'{name}: {SWEEP_OWNED[name]}')
        if name in sim_values:
            raise ParameterError('sim_parameters', f'{name} given twice')
        sim_values[name] = value
    for name, choices in (('clutch_config', CLUTCH_CONFIGS), ('excitation', EXCITATIONS)):
        v = get(name)
        if v == '':
            continue
        if v not in choices:
            raise ParameterError(name, f'{v!r} is not one of {", ".join(choices)} '
                                 "(or '' to keep the sim's)")
        if name in sim_values and sim_values[name] != v:
            raise ParameterError(name, 'also given in sim_parameters')
        sim_values[name] = v
    amp = float(get('excitation_amplitude'))
    if amp >= 0:
        try:
            amp = BY_NAME['excitation_amplitude'].check(amp)
        except ParameterError as exc:
            raise ParameterError('excitation_amplitude', exc.reason) from None
        if 'excitation_amplitude' in sim_values and sim_values['excitation_amplitude'] != amp:
            raise ParameterError('excitation_amplitude', 'also given in sim_parameters')
        sim_values['excitation_amplitude'] = amp
    mode = get('mode')
    if mode not in MODES:
        raise ParameterError('mode', f'{mode!r} is not one of {", ".join(MODES)}')
    out_dir, out_name = get('output_dir') or '.', get('output_name')
    if not re.fullmatch(r'[A-Za-z0-9][A-Za-z0-9_.-]*', out_name or ''):
        raise ParameterError('output_name',
                             f'{out_name!r} is not a file stem (letters, digits, _ . -)')
    if not Path(out_dir).is_dir():
        raise ParameterError('output_dir', f'{out_dir!r} is not a directory')
    timeouts = {}
    for name in ('point_timeout', 'sim_timeout'):
        v = float(get(name))
        if not v > 0:
            raise ParameterError(name, f'{v:g} s must be > 0')
        timeouts[name] = v
    return SweepConfig(sim_node=resolve_node_name(get('sim_node'), namespace), f_start=f_start,
                       f_stop=f_stop, ratio=ratio, points=points, speed_unit=unit,
                       direction=direction, settle_steps=settle, average_steps=average,
                       sim_values=sim_values, sim_parameters=texts, output_dir=out_dir,
                       output_name=out_name, mode=mode, **timeouts)


# ---------------------------------------------------------------------------- outputs
def _format(v):
    # exactly as sweep.write_csv formats a value
    return repr(float(v)) if isinstance(v, float) else v


class CsvAppender:
    """The CSV of ``sweep.write_csv``, one row at a time: every completed point is on disk."""

    def __init__(self, path: Path):
        import csv
        self.path = Path(path)
        self._fh = open(self.path, 'w', newline='')
        self._w = csv.DictWriter(self._fh, fieldnames=CSV_COLUMNS, extrasaction='ignore')
        self._w.writeheader()
        self._fh.flush()

    def append(self, row: dict) -> None:
        self._w.writerow({k: _format(v) for k, v in row.items()})
        self._fh.flush()

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.close()


def point_message(row: dict) -> Float64MultiArray:
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label='sweep_point', size=POINT_SIZE,
                                          stride=POINT_SIZE)]
    vals = [float(row[k]) if k != 'direction' else (1.0 if row[k] == 'up' else -1.0)
            for k in POINT_FIELDS]
    msg.data = vals
    return msg


# ---------------------------------------------------------------------------- the node
class SweepError(RuntimeError):
    """The sweep cannot go on; the text names the point and the cause."""


class SweepStopped(Exception):
    """~/stop was called."""


class _Yield:
    """Give the executor one turn (it resumes the task at its next wake-up)."""

    def __await__(self):
        yield


def _descriptor(description: str, type_: int, *, lo=None, hi=None, integer=False,
                choices=None) -> ParameterDescriptor:
    d = ParameterDescriptor(description=description, type=type_)
    if lo is not None:
        if integer:
            d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
        else:
            d.floating_point_range = [FloatingPointRange(from_value=float(lo),
                                                         to_value=float(hi), step=0.0)]
    if choices:
        d.additional_constraints = 'one of: ' + ', '.join(repr(c) for c in choices)
    return d


D, S, B, L, SA = (ParameterType.PARAMETER_DOUBLE, ParameterType.PARAMETER_STRING,
                  ParameterType.PARAMETER_BOOL, ParameterType.PARAMETER_INTEGER,
                  ParameterType.PARAMETER_STRING_ARRAY)

#: name -> (default, descriptor): the node's parameters, as docs/sweep.md lists them.
PARAMETERS = {
    'sim_node': ('/sim_node', _descriptor(
        'Fully qualified name of the sim node to sweep; its services are <name>/pause, /step, '
        '/reset and its dte_batch topic is in its namespace', S)),
    'f_start': (1000.0, _descriptor(
        'First (lowest) speed of the grid [Hz mesh frequency, or rpm with speed_unit rpm]',
        D, lo=0.0, hi=1e6)),
    'f_stop': (5000.0, _descriptor(
        'Last (highest) speed of the grid, must be above f_start [Hz, or rpm]', D, lo=0.0, hi=1e6)),
    'ratio': (1.01, _descriptor(
        'Constant ratio between neighbouring points, > 1 (ignored when points >= 2)',
        D, lo=1.0, hi=100.0)),
    'points': (0, _descriptor(
        'Points per direction, log-spaced from f_start to f_stop; 0 uses ratio instead',
        L, lo=0, hi=100000, integer=True)),
    'speed_unit': ('hz', _descriptor(
        'Unit of f_start and f_stop: hz (mesh frequency) or rpm (input shaft speed, '
        'mesh frequency = rpm * gear1_teeth / 60)', S, choices=SPEED_UNITS)),
    'direction': ('updown', _descriptor(
        'up, down, or updown (the down branch starts where the up branch ended)', S,
        choices=DIRECTIONS)),
    'settle_steps': (100_000, _descriptor(
        'Integration steps discarded after each speed change [steps]', L, lo=0, hi=10**12,
        integer=True)),
    'average_steps': (10_000, _descriptor(
        'Integration steps of each measured window; one tick of the sim [steps]', L, lo=1,
        hi=MAX_TICK_STEPS, integer=True)),
    'mode': ('stepped', _descriptor(
        'stepped: the sim is paused and stepped, and the results are bit for bit batch_sweep\'s; '
        'live: the sim plays at its own pace and each point is measured from the first tick '
        'at the new speed (windows must then be whole ticks of the sim)', S, choices=MODES)),
    'excitation': ('', _descriptor(
        "Excitation to command: none, driver, load or both ('' keeps the sim's)", S,
        choices=('',) + EXCITATIONS)),
    'excitation_amplitude': (-1.0, _descriptor(
        "Excitation amplitude to command [m] (negative keeps the sim's)", D, lo=-1.0, hi=0.01)),
    'clutch_config': ('', _descriptor(
        "Clutch configuration to command: NC, CI, CO or CB ('' keeps the sim's)", S,
        choices=('',) + CLUTCH_CONFIGS)),
    'sim_parameters': ([], _descriptor(
        'Other sim parameters to set before the sweep, as NAME=VALUE with the sim\'s names '
        '(e.g. backlash=0.0002, clutch_stiffness=20000)', SA)),
    'output_dir': ('.', _descriptor('Directory of the CSV and the JSON summary', S)),
    'output_name': ('sweep', _descriptor('File stem: <output_dir>/<output_name>.csv and .json', S)),
    'autostart': (True, _descriptor('Start the sweep as soon as the node is up', B)),
    'running': (False, _descriptor(
        'True while a sweep runs. Set it true to start one, false to stop it (as ~/start and '
        '~/stop); the node sets it itself when a sweep starts and ends', B)),
    'exit_when_done': (True, _descriptor(
        'Exit when the sweep ends (code 0 done, 1 failed, 3 stopped); false keeps the node up '
        'for ~/start', B)),
    'point_timeout': (60.0, _descriptor(
        'Wall time one point may take before the sweep fails [s]', D, lo=0.0, hi=1e6)),
    'sim_timeout': (30.0, _descriptor(
        'Wall time to wait for the sim node to appear [s]', D, lo=0.0, hi=1e6)),
}


#: the string parameters with a fixed set of values
CHOICES = {'speed_unit': SPEED_UNITS, 'direction': DIRECTIONS, 'mode': MODES,
           'excitation': ('',) + EXCITATIONS, 'clutch_config': ('',) + CLUTCH_CONFIGS}


class SweepNode(Node):
    """Runs sweeps on a sim node; see the module docstring."""

    def __init__(self, **kwargs):
        super().__init__('sweep_node', **kwargs)
        for name, (default, desc) in PARAMETERS.items():
            if desc.type == SA:
                # rclpy types an empty list default as a byte array: declare by type instead
                self.declare_parameter(name, Parameter.Type.STRING_ARRAY, desc)
                try:
                    self.get_parameter(name)
                except ParameterUninitializedException:
                    self.set_parameters([Parameter(name, Parameter.Type.STRING_ARRAY, [])])
            else:
                self.declare_parameter(name, default, desc)
        self._mirroring = False
        self._state = 'idle'
        self.add_on_set_parameters_callback(self._on_set)
        self.add_post_set_parameters_callback(self._after_set)
        # checked now, so that main exits 2 at once on a bad launch
        self._config = self.read_config()

        self._task = None
        self._stop = False
        self._outcome: str | None = None
        self._error: str | None = None
        self._rows: list[dict] = []
        self._summary: dict | None = None
        self.exit_future = Future()
        self._inbox = collections.deque()
        self._sub = None
        self._sub_topic = None
        self._sim = None
        self._csv: CsvAppender | None = None
        self._vanished_since = None

        # no QoS event handlers on the publishers: each is one more entity in every executor
        # wait, and the executor waits about twenty times a point
        quiet = PublisherEventCallbacks(use_default_callbacks=False)
        self._pub_odte = self.create_publisher(JointState, ODTE_TOPIC, QoSProfile(
            depth=1000, reliability=ReliabilityPolicy.RELIABLE), event_callbacks=quiet)
        self._pub_point = self.create_publisher(Float64MultiArray, POINT_TOPIC, QoSProfile(
            depth=1000, reliability=ReliabilityPolicy.RELIABLE), event_callbacks=quiet)
        self._pub_summary = self.create_publisher(String, SUMMARY_TOPIC, QoSProfile(
            depth=1, reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL), event_callbacks=quiet)
        self._pub_diag = self.create_publisher(DiagnosticArray, I.DIAGNOSTICS, 10,
                                               event_callbacks=quiet)
        self.create_service(Trigger, SRV_START, self._srv_start)
        self.create_service(Trigger, SRV_STOP, self._srv_stop)
        self._watchdog = self.create_timer(WATCHDOG_S, self._on_watchdog)
        self._autostart_timer = None
        if self.get_parameter('autostart').value or self.get_parameter('running').value:
            self._autostart_timer = self.create_timer(0.0, self._on_autostart)
        else:
            self.get_logger().info(f'ready: call {self.get_fully_qualified_name()}/start to '
                                   f'sweep {self._config.sim_node}')

    # ------------------------------------------------------------------ parameters
    def read_config(self) -> SweepConfig:
        return make_config(lambda n: self.get_parameter(n).value, self.get_namespace())

    def _on_set(self, params) -> SetParametersResult:
        if self._mirroring:
            return SetParametersResult(successful=True)
        others = [p.name for p in params if p.name != 'running']
        if self._state == 'running' and others:
            return SetParametersResult(successful=False, reason=(
                f'{", ".join(others)}: a sweep is running; stop it first (~/stop, or running '
                'false)'))
        for p in params:
            if p.name == 'running' and p.value and self._state != 'running':
                try:
                    self.read_config()
                except ParameterError as exc:
                    return SetParametersResult(successful=False,
                                               reason=f'running: bad parameter: {exc}')
            choices = CHOICES.get(p.name)
            if choices is not None:
                if p.value not in choices:
                    return SetParametersResult(successful=False, reason=(
                        f'{p.name}: {p.value!r} is not one of {", ".join(map(repr, choices))}'))
            if p.name == 'sim_parameters':
                for text in p.value or []:
                    if text.strip():
                        try:
                            parse_assignment(text)
                        except ParameterError as exc:
                            return SetParametersResult(successful=False,
                                                       reason=f'sim_parameters: {exc}')
        return SetParametersResult(successful=True)

    def _after_set(self, params) -> None:
        if self._mirroring:
            return
        for p in params:
            if p.name == 'running':
                if p.value and self._state != 'running':
                    ok, msg = self.start()
                    if not ok:
                        self.get_logger().error(msg)
                elif not p.value and self._state == 'running':
                    self._stop = True

    def _mirror_running(self, value: bool) -> None:
        """Keep the ``running`` parameter true exactly while a sweep runs."""
        if self.get_parameter('running').value == value or not self.context.ok():
            return
        self._mirroring = True
        try:
            self.set_parameters([Parameter('running', value=value)])
        finally:
            self._mirroring = False

    # ------------------------------------------------------------------ state
    @property
    def state(self) -> str:
        return self._state

    @property
    def outcome(self) -> str | None:
        return self._outcome

    @property
    def error(self) -> str | None:
        return self._error

    @property
    def rows(self) -> list[dict]:
        return list(self._rows)

    @property
    def summary(self) -> dict | None:
        return self._summary

    @property
    def exit_code(self) -> int:
        return EXIT_CODES.get(self._outcome or 'done', 0)

    def start(self) -> tuple[bool, str]:
        """Start a sweep with the current parameters (what ~/start does)."""
        if self._state == 'running':
            return False, 'a sweep is already running'
        try:
            cfg = self.read_config()
        except ParameterError as exc:
            return False, f'bad parameter: {exc}'
        if self.executor is None:
            return False, 'the node is not on an executor'
        self._config = cfg
        self._stop = False
        self._state = 'running'
        self._outcome = None
        self._error = None
        self._summary = None
        self._task = self.executor.create_task(self._run(cfg))
        self._mirror_running(True)
        return True, f'sweep started: {cfg.sim_node}, results in {cfg.csv_path}'

    def _on_autostart(self):
        self.destroy_timer(self._autostart_timer)
        self._autostart_timer = None
        ok, msg = self.start()
        if not ok:
            self.get_logger().error(msg)

    def _srv_start(self, request, response):
        response.success, response.message = self.start()
        return response

    def _srv_stop(self, request, response):
        if self._state != 'running':
            response.success = False
            response.message = f'no sweep running ({self._state})'
            return response
        self._stop = True
        response.success = True
        response.message = f'stopping after {len(self._rows)} completed points'
        return response

    def flush(self, timeout_s: float = 1.0) -> None:
        """Give the result topics' readers a moment to acknowledge before the process ends."""
        from rclpy.duration import Duration
        for pub in (self._pub_point, self._pub_odte, self._pub_summary):
            pub.wait_for_all_acked(Duration(seconds=timeout_s))

    def interrupt(self) -> None:
        """A signal ends the process: keep what is measured, write the summary (no ROS calls)."""
        if self._state != 'running':
            return
        if self._task is not None and not self._task.done():
            self._task.cancel()
        self._finish('interrupted', 'interrupted by a signal', restore_ok=False)

    # ------------------------------------------------------------------ waiting
    async def _until(self, cond, deadline: float, what: str, point: str = '') -> None:
        while True:
            if not self.context.ok():
                raise _Shutdown()
            # the budget first: a point that took too long failed, even if it is done now
            if time.monotonic() > deadline:
                present = self._sim_ready and self._sim_present()
                raise SweepError(f'{point}{what}: no answer within the {self._timeout_name} '
                                 f'of {self._timeout_len:g} s wall'
                                 + ('' if present or not self._sim_ready
                                    else f'; {self._cfg.sim_node} is gone'))
            if cond():
                return
            if self._stop:
                raise SweepStopped()
            self._check_sim_present(point)
            await _Yield()

    def _arm(self, name: str) -> None:
        """Start the wall-clock budget of what comes next (point_timeout or sim_timeout)."""
        self._timeout_name = name
        self._timeout_len = getattr(self._cfg, name)
        self._deadline = time.monotonic() + self._timeout_len

    def _sim_present(self) -> bool:
        sim = self._sim
        return (sim is not None and sim['step'].service_is_ready()
                and self._sub is not None and self._sub.get_publisher_count() > 0)

    def _check_sim_present(self, point: str) -> None:
        if not self._sim_ready:
            return
        if self._sim_present():
            self._vanished_since = None
            return
        now = time.monotonic()
        if self._vanished_since is None:
            self._vanished_since = now
        elif now - self._vanished_since > VANISH_GRACE_S:
            raise SweepError(f'{point}the sim node {self._cfg.sim_node} vanished (its ~/step '
                             'service and dte_batch publisher are gone)')

    async def _call(self, name: str, point: str = '') -> Trigger.Response:
        fut = self._sim[name].call_async(Trigger.Request())
        await self._until(fut.done, self._deadline, f'{self._cfg.sim_node}/{name}', point)
        return fut.result()

    def _send_set(self, values: dict) -> Future:
        """Send one atomic change (one revision of the sim)."""
        self._current.update(values)
        return self._params.set_parameters_atomically(
            [Parameter(k, value=v) for k, v in values.items()])

    async def _await_set(self, fut: Future, values: dict, point: str, what: str) -> None:
        await self._until(fut.done, self._deadline, 'set_parameters_atomically', point)
        result = fut.result().result
        if not result.successful:
            raise SweepError(f'{point}{self._cfg.sim_node} refused {what} '
                             f'({", ".join(f"{k}={v!r}" for k, v in values.items())}): '
                             f'{result.reason}')
        if self._rev_latest is not None:
            self._rev_latest += 1

    async def _get(self, names: list[str]) -> dict:
        fut = self._params.get_parameters(names)
        await self._until(fut.done, self._deadline, 'get_parameters')
        values = fut.result().values
        if len(values) != len(names):
            raise SweepError(f'{self._cfg.sim_node} returned {len(values)} of {len(names)} '
                             'parameters: is it a gear_rig_sim sim_node?')
        out = {}
        for n, v in zip(names, values):
            if v.type == ParameterType.PARAMETER_NOT_SET:
                raise SweepError(f'{self._cfg.sim_node} has no parameter {n!r}: is it a '
                                 'gear_rig_sim sim_node?')
            out[n] = parameter_value_to_python(v)
        return out

    # ------------------------------------------------------------------ batches
    def _on_batch(self, data) -> None:
        if self._state != 'running':
            return                            # a playing sim between sweeps: not ours to keep
        try:
            self._inbox.append(split_dte_batch(data))
        except ValueError as exc:
            self._inbox.append(exc)

    def _connect(self, cfg: SweepConfig) -> None:
        ns = cfg.sim_node.rsplit('/', 1)[0] or ''
        topic = f'{ns}/{I.DTE_BATCH}'
        if self._sub is not None and self._sub_topic != topic:
            self.destroy_subscription(self._sub)
            self._sub = None
        if self._sub is None:
            # keep-all: a point's batches are never dropped on our side
            qos = QoSProfile(history=HistoryPolicy.KEEP_ALL,
                             reliability=ReliabilityPolicy.RELIABLE)
            self._sub = self.create_subscription(Float64MultiArray, topic, self._on_batch, qos,
                                                 raw=True)
            self._sub_topic = topic
        if self._sim is None or self._sim['name'] != cfg.sim_node:
            if self._sim is not None:
                for k in ('pause', 'step', 'reset'):
                    self.destroy_client(self._sim[k])
            self._sim = {'name': cfg.sim_node}
            for k, srv in (('pause', I.SRV_PAUSE), ('step', I.SRV_STEP), ('reset', I.SRV_RESET)):
                self._sim[k] = self.create_client(Trigger, cfg.sim_node + srv[1:])
            self._params = AsyncParameterClient(self, cfg.sim_node)

    def _check_batch(self, h, s, ctx: dict, label: str) -> None:
        """Every check that makes a lost, foreign or early batch fail loudly."""
        self._check_stream(h, s, label)      # a gap first: it explains whatever follows
        self._check_run(h, s, ctx, label)

    def _check_run(self, h, s, ctx: dict, label: str) -> None:
        """The batch ran as the sweep commanded: tick size, revision, mesh frequency."""
        seq = int(h[I.H_SEQUENCE])
        if s.size != ctx['steps']:
            raise SweepError(f'{label}dte_batch {seq} has {s.size} samples, expected a tick '
                             f'of {ctx["steps"]}')
        rev = int(h[I.H_REVISION])
        if ctx['rev'] is None:               # the first batch after the reset
            ctx['rev'] = self._rev_latest = rev
        elif rev != ctx['rev']:
            raise SweepError(f'{label}dte_batch {seq} runs with parameter revision {rev}, '
                             f'expected {ctx["rev"]}: another client changed the sim '
                             'during the sweep')
        f = ctx['f']
        if h[I.H_MESH_FREQUENCY] != f or h[I.H_MESH_FREQUENCY_END] != f:
            raise SweepError(f'{label}dte_batch {seq} ran at {h[I.H_MESH_FREQUENCY]!r} .. '
                             f'{h[I.H_MESH_FREQUENCY_END]!r} Hz, commanded {f!r} Hz')

    def _check_stream(self, h, s, label: str) -> None:
        """The batch is the next one of the sweep's epoch: nothing lost, nothing re-initialised."""
        seq = int(h[I.H_SEQUENCE])
        if seq != self._next_seq:
            raise SweepError(f'{label}lost dte_batch: expected sequence {self._next_seq}, '
                             f'got {seq}')
        first = int(h[I.H_FIRST_STEP])
        if self._next_step is not None and first != self._next_step:
            raise SweepError(f'{label}dte_batch {seq} starts at step {first}, expected '
                             f'{self._next_step}')
        if self._last_dte is not None and h[I.H_DTE_BEFORE] != self._last_dte:
            raise SweepError(f'{label}dte_batch {seq} does not continue the previous one '
                             '(H_DTE_BEFORE differs from its last sample)')
        if int(h[I.H_EPOCH]) != self._epoch:
            raise SweepError(f'{label}the sim was re-initialised during the sweep (epoch '
                             f'{int(h[I.H_EPOCH])}, the sweep reset it to {self._epoch})')
        if self._half_backlash is None:
            self._half_backlash = float(h[I.H_HALF_BACKLASH])
            self._dt = float(h[I.H_DT])
        elif h[I.H_HALF_BACKLASH] != self._half_backlash or h[I.H_DT] != self._dt:
            raise SweepError(f'{label}backlash or dt changed during the sweep')
        self._next_seq = seq + 1
        self._next_step = first + s.size
        self._last_dte = float(s[-1])
        self._sim_steps += s.size

    async def _collect(self, call: '_Call', ctx: dict, fut, label: str, on_first) -> tuple:
        """Wait for the answer of one ~/step call and its ``call.ticks`` batches; return the
        last batch. ``on_first()`` runs once the first batch is in (the sim is then busy in
        this call's ticks)."""
        got = 0
        last = None

        def progressed():
            nonlocal got, last
            while self._inbox:
                item = self._pop_batch(label)
                h, s = item
                if got == 0 and int(h[I.H_SEQUENCE]) < self._next_seq:
                    continue                 # published before the sweep's reset
                self._check_batch(h, s, ctx, label)
                got += 1
                last = item
                if got == 1:
                    on_first()
                if got > call.ticks:
                    raise SweepError(f'{label}more batches than the {call.ticks} ticks stepped')
            if fut.done():
                r = fut.result()
                if not r.success:
                    raise _StepFailed(r.message)
            return fut.done() and got == call.ticks

        await self._until(progressed, self._deadline, f'{self._cfg.sim_node}/step', label)
        return last

    def _calls(self) -> list['_Call']:
        n = len(self._plan)
        ticks = tick_plan(self._cfg.settle_steps, self._cfg.average_steps)
        out = []
        for i, (direction, f) in enumerate(self._plan):
            for j, (steps, k) in enumerate(ticks):
                out.append(_Call(i, n, direction, float(f), steps, k, j == 0,
                                 j == len(ticks) - 1))
        return out

    def _change_for(self, call: '_Call') -> dict:
        want = {'mesh_frequency': call.f, 'steps_per_tick': call.steps, 'step_ticks': call.ticks}
        return {k: v for k, v in want.items() if self._current.get(k) != v}

    async def _sweep(self) -> None:
        """Every point, one ~/step call after another.

        Pipelined: the parameter change of the next call goes out as soon as the first batch of
        the current one is in, so the sim (which serves one request at a time) applies it after
        the current call's ticks, at the next call's first tick; the batch checks would catch it
        otherwise. A finished point's row is computed and written while the sim runs the next.
        """
        calls = self._calls()
        pre = None                            # (call index, change, future) sent ahead
        for k, call in enumerate(calls):
            label = call.label
            if call.first:
                self._arm('point_timeout')
                self._point_t0 = time.monotonic()
            if pre is not None and pre[0] == k:
                await self._await_set(pre[2], pre[1], label, 'the next point')
                pre = None
            else:
                change = self._change_for(call)
                if change:
                    await self._await_set(self._send_set(change), change, label,
                                          'the next point')
            self._check_inbox_empty(label)
            ctx = {'f': call.f, 'steps': call.steps, 'rev': self._rev_latest}
            fut = self._sim['step'].call_async(Trigger.Request())
            self._emit_stash()                # overlaps with the sim's ticks

            def send_next(k=k):
                nonlocal pre
                if k + 1 < len(calls):
                    change = self._change_for(calls[k + 1])
                    if change:
                        pre = (k + 1, change, self._send_set(change))
            try:
                last = await self._collect(call, ctx, fut, label, send_next)
            except _StepFailed as exc:
                if 'fault' not in str(exc):
                    raise SweepError(f'{label}{self._cfg.sim_node}/step failed: {exc}') from None
                row = self._base_row(call)
                row.update({c: float('nan') for c in CSV_COLUMNS if c not in row})
                row['status'] = f'fault: {exc}'
                self._emit(row, call, None)
                raise SweepError(f'{label}numerical fault: {exc}') from None
            if call.last:
                self._point_walls.append(time.monotonic() - self._point_t0)
                self._stash = (call, [last])
        self._emit_stash()

    async def _sweep_live(self) -> None:
        """Every point on a playing sim: set the speed, then measure from the first tick that
        runs with it (the ticks before it, at the previous speed, are dropped)."""
        cfg, n, tick = self._cfg, len(self._plan), self._tick_steps
        n_settle, n_avg = cfg.settle_steps // tick, cfg.average_steps // tick
        prev_rev = None
        for i, (direction, f) in enumerate(self._plan):
            call = _Call(i, n, direction, float(f), tick, n_settle + n_avg, True, True)
            label = call.label
            self._arm('point_timeout')
            t0 = time.monotonic()
            change = {'mesh_frequency': call.f} if self._current.get(
                'mesh_frequency') != call.f else {}
            if change:
                await self._await_set(self._send_set(change), change, label, 'the next point')
            ctx = {'f': call.f, 'steps': tick, 'rev': self._rev_latest}
            self._emit_stash()
            window = await self._collect_live(ctx, prev_rev, n_settle, n_avg, label)
            prev_rev = ctx['rev']
            self._point_walls.append(time.monotonic() - t0)
            self._stash = (call, window)
        self._emit_stash()

    async def _collect_live(self, ctx: dict, prev_rev, n_settle: int, n_avg: int,
                            label: str) -> list:
        """The average window's batches: ``n_settle`` ticks after the first tick with the
        point's revision are discarded, the next ``n_avg`` kept; later ones stay queued."""
        got = 0
        window = []

        def progressed():
            nonlocal got
            while self._inbox:
                item = self._pop_batch(label)
                h, s = item
                if got == 0 and int(h[I.H_SEQUENCE]) < self._next_seq:
                    continue                 # published before the sweep's reset
                self._check_stream(h, s, label)
                if got == 0 and ctx['rev'] is not None and int(h[I.H_REVISION]) != ctx['rev']:
                    if int(h[I.H_REVISION]) == prev_rev:
                        continue             # the previous speed, until the change lands
                self._check_run(h, s, ctx, label)
                got += 1
                if got > n_settle:
                    window.append(item)
                if got == n_settle + n_avg:
                    return True
            return False

        await self._until(progressed, self._deadline, f'the ticks of {self._cfg.sim_node}',
                          label)
        return window

    def _pop_batch(self, label: str):
        """The next (header, samples) from the inbox; an unreadable batch fails the point."""
        item = self._inbox.popleft()
        if isinstance(item, Exception):
            raise SweepError(f'{label}unreadable dte_batch: {item}')
        return item

    def _check_inbox_empty(self, label: str) -> None:
        while self._inbox:                   # anything here now was not asked for
            item = self._pop_batch(label)
            if self._next_seq is not None and int(item[0][I.H_SEQUENCE]) >= self._next_seq:
                raise SweepError(f'{label}the sim published tick {int(item[0][I.H_SEQUENCE])} '
                                 'that the sweep did not step (is it playing, or is another '
                                 'client stepping it?)')

    def _base_row(self, call: '_Call') -> dict:
        return {'direction': call.direction, 'point': call.point, 'mesh_frequency_hz': call.f,
                'shaft_speed_rpm': 60.0 * call.f / self._teeth}

    def _emit_stash(self, publish: bool = True) -> None:
        """Compute, write and publish the row of the point whose batches are all in."""
        if self._stash is None:
            return
        call, batches = self._stash
        self._stash = None
        row = self._base_row(call)
        h0, h, s = batches[0][0], batches[-1][0], batches[-1][1]
        samples = s if len(batches) == 1 else np.concatenate([b[1] for b in batches])
        acc = accumulate_samples(samples, float(h0[I.H_DTE_BEFORE]),
                                 float(h0[I.H_HALF_BACKLASH]))
        for a, k in ((K.A_IN_DISENGAGED, I.H_CLUTCH_IN_DISENGAGED),
                     (K.A_OUT_DISENGAGED, I.H_CLUTCH_OUT_DISENGAGED),
                     (K.A_IN_EVENTS, I.H_CLUTCH_IN_EVENTS),
                     (K.A_OUT_EVENTS, I.H_CLUTCH_OUT_EVENTS),
                     (K.A_SUM_THETA1, I.H_SUM_THETA1), (K.A_SUM_THETA2, I.H_SUM_THETA2)):
            total = batches[0][0][k]          # one tick (stepped): the kernel's own value
            for b in batches[1:]:
                total += b[0][k]              # several (live): the sum of the tick sums
            acc[a] = total
        stats = from_accumulator(acc).as_dict()
        stats.pop('steps')
        row.update(stats)
        row['status'] = 'ok'
        self._emit(row, call, float(h[I.H_FIRST_TIME] + (s.size - 1) * h[I.H_DT]), publish)

    def _emit(self, row: dict, call: '_Call', end_time, publish: bool = True) -> None:
        self._rows.append(row)
        self._csv.append(row)
        if not publish:
            return
        self._publish_point(row, end_time)
        if row['status'] == 'ok':
            self.get_logger().info(
                f'point {call.point + 1}/{call.points} {call.direction:>4} {call.f:9.2f} Hz  '
                f'ODTE {row["odte_m"]:.4e} m  ({100.0 * (call.point + 1) / call.points:.1f} %)')
        self._publish_diagnostics(call.point + 1, call.points, call.direction, call.f,
                                  row['odte_m'])

    # ------------------------------------------------------------------ the sweep
    async def _run(self, cfg: SweepConfig):
        self._cfg = cfg
        self._rows = []
        self._t0 = time.monotonic()
        self._sim_ready = False
        self._rev_latest = None
        self._epoch = None
        self._next_seq = None
        self._next_step = None
        self._last_dte = None
        self._half_backlash = None
        self._dt = None
        self._sim_steps = 0
        self._restore = None
        self._model_values = None
        self._plan = []
        self._point_walls = []
        self._stash = None
        self._t_swept = None
        self._timeout_name, self._timeout_len = 'sim_timeout', cfg.sim_timeout
        self._inbox.clear()
        log = self.get_logger()
        try:
            self._csv = CsvAppender(cfg.csv_path)
        except OSError as exc:
            self._csv = None
            self._finish('failed', f'cannot write {cfg.csv_path}: {exc}', restore_ok=False)
            return
        try:
            await self._prepare(cfg)
            await (self._sweep_live() if cfg.mode == 'live' else self._sweep())
            outcome, error = 'done', None
        except _Shutdown:
            self._finish('interrupted', 'interrupted by a signal', restore_ok=False)
            return
        except SweepStopped:
            outcome, error = 'stopped', 'stopped through ~/stop'
        except SweepError as exc:
            outcome, error = 'failed', str(exc)
        except Exception as exc:       # a bug must still end the sweep visibly
            if not self.context.ok():  # rcl calls fail once a signal shut the context down
                self._finish('interrupted', 'interrupted by a signal', restore_ok=False)
                return
            outcome, error = 'failed', f'{type(exc).__name__}: {exc}'
        self._emit_stash()
        if outcome != 'done':
            log.error(f'sweep {outcome}: {error}; {len(self._rows)} completed points are in '
                      f'{cfg.csv_path}')
        if self._restore:
            try:
                self._stop = False
                self._arm('point_timeout')
                self._deadline = min(self._deadline, time.monotonic() + 5.0)
                await self._await_set(self._send_set(self._restore), self._restore, '',
                                      'the restore of its settings')
            except (SweepError, SweepStopped) as exc:
                log.warning(f'could not restore the sim settings {self._restore}: {exc}')
            except Exception:
                if self.context.ok():
                    raise
                self._finish('interrupted', 'interrupted by a signal', restore_ok=False)
                return
        self._finish(outcome, error)

    async def _prepare(self, cfg: SweepConfig) -> None:
        """Find the sim, pause it, set its parameters, reset it at the first point."""
        log = self.get_logger()
        self._connect(cfg)
        self._arm('sim_timeout')
        log.info(f'waiting for {cfg.sim_node}')
        await self._until(lambda: (self._params.services_are_ready()
                                   and all(self._sim[k].service_is_ready()
                                           for k in ('pause', 'step', 'reset'))
                                   and self._sub.get_publisher_count() > 0),
                          self._deadline, f'{cfg.sim_node} (its parameter services, ~/pause, '
                          f'~/step, ~/reset and {self._sub_topic})')
        self._sim_ready = True
        self._arm('point_timeout')
        old = await self._get(list(RESTORED) + ['mesh_frequency'])
        live = cfg.mode == 'live'
        values = dict(cfg.sim_values)
        values['speed_ramp_rate'] = 0.0
        if live:
            self._tick_steps = int(old['steps_per_tick'])
            for name in ('settle_steps', 'average_steps'):
                if getattr(cfg, name) % self._tick_steps:
                    raise SweepError(
                        f'before the first point: {name} = {getattr(cfg, name)} is not a whole '
                        f'number of the sim\'s ticks (steps_per_tick = {self._tick_steps}); '
                        'live mode measures whole ticks')
            self._current = dict(old)
            self._restore = {k: old[k] for k in ('paused', 'speed_ramp_rate')}
            ticks = [(self._tick_steps, (cfg.settle_steps + cfg.average_steps)
                      // self._tick_steps)]
        else:
            r = await self._call('pause')
            if not r.success:
                raise SweepError(f'before the first point: {cfg.sim_node}/pause failed: '
                                 f'{r.message}')
            self._current = dict(old, paused=True)
            # what the sweep changes on its own account goes back when it ends
            self._restore = {k: old[k] for k in RESTORED}
            ticks = tick_plan(cfg.settle_steps, cfg.average_steps)
            values.update(real_time_factor=0.0, steps_per_tick=ticks[0][0],
                          step_ticks=ticks[0][1])
        teeth_values = await self._get(['gear1_teeth']) if 'gear1_teeth' not in values else \
            {'gear1_teeth': values['gear1_teeth']}
        self._teeth = int(teeth_values['gear1_teeth'])
        try:
            self._plan = cfg.plan(self._teeth)
        except ParameterError as exc:
            raise SweepError(f'before the first point: {exc}') from None
        values['mesh_frequency'] = float(self._plan[0][1])
        # everything in one atomic change: a refusal leaves the sim as it was
        await self._await_set(self._send_set(values), values, 'before the first point: ',
                              'the sweep settings')
        self._model_values = await self._get([p.name for p in MODEL_PARAMETERS])
        self._inbox.clear()
        r = await self._call('reset')
        m = re.search(r'at tick (\d+) \(epoch (\d+)\)', r.message or '')
        if not r.success or m is None:
            raise SweepError(f'before the first point: {cfg.sim_node}/reset answered '
                             f'{r.success}, {r.message!r} (expected "... at tick N (epoch E)")')
        self._t_swept = time.monotonic()
        self._next_seq = int(m.group(1)) + 1
        self._epoch = int(m.group(2))
        if live and self._current.get('paused'):
            await self._await_set(self._send_set({'paused': False}), {'paused': False},
                                  'before the first point: ', 'to play')
        log.info(f'{cfg.sim_node} reset at tick {m.group(1)}; sweeping '
                 f'{len(self._plan)} points, {cfg.direction}, '
                 f'{self._plan[0][1]:g}..{max(f for _, f in self._plan):g} Hz, windows '
                 f'{cfg.settle_steps}/{cfg.average_steps} steps, ticks {ticks}'
                 + (', live' if live else ''))

    # ------------------------------------------------------------------ publishing
    def _publish_point(self, row: dict, end_time) -> None:
        js = JointState()
        ns = int(round((end_time or 0.0) * 1e9))
        js.header.stamp.sec, js.header.stamp.nanosec = ns // 10**9, ns % 10**9
        js.name = [f'odte_{row["direction"]}']
        js.position = [float(row['odte_m'])]
        js.velocity = [float(row['mesh_frequency_hz'])]
        self._pub_odte.publish(js)
        self._pub_point.publish(point_message(row))

    def _publish_diagnostics(self, done: int, n: int, direction='', f=float('nan'),
                             odte=float('nan')) -> None:
        pct = 100.0 * done / n if n else 0.0
        st = self._state if self._outcome is None else self._outcome
        level = DiagnosticStatus.ERROR if st in ('failed',) else DiagnosticStatus.OK
        msg = (f'{st}: point {done}/{n} ({pct:.1f} %)' if self._error is None
               else f'{st}: {self._error}')
        status = DiagnosticStatus(
            level=level, name=f'{self.get_fully_qualified_name()}: sweep',
            hardware_id='gear_rig_sim', message=msg,
            values=[KeyValue(key=k, value=str(v)) for k, v in (
                ('state', st), ('progress_percent', f'{pct:.2f}'), ('points_done', done),
                ('points_planned', n), ('direction', direction),
                ('mesh_frequency_hz', f'{f:.6g}'), ('odte_m', f'{odte:.6e}'),
                ('sim_node', getattr(self, '_cfg', self._config).sim_node),
                ('csv', str(getattr(self, '_cfg', self._config).csv_path)))])
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [status]
        self._pub_diag.publish(arr)

    def _on_watchdog(self) -> None:
        """Wakes the executor, so that waits time out and ~/stop acts promptly."""

    # ------------------------------------------------------------------ the end
    def _finish(self, outcome: str, error: str | None, restore_ok: bool = True) -> None:
        if self._state != 'running':
            return
        cfg = self._cfg
        self._outcome, self._error = outcome, error
        self._state = outcome
        self._mirror_running(False)
        if self._csv is not None:
            if getattr(self, '_stash', None) is not None:
                self._emit_stash(publish=restore_ok and self.context.ok())
            self._csv.close()
        rows = list(self._rows)
        summary = summarize(rows)
        wall = time.monotonic() - self._t0
        summary.update({
            'outcome': outcome, 'error': error, 'exit_code': EXIT_CODES[outcome],
            'csv': str(cfg.csv_path), 'rows': len(rows), 'planned_points': len(self._plan),
            'inputs': {
                'sim_node': cfg.sim_node,
                'sweep': {'grid_hz': ([min(f for _, f in self._plan),
                                       max(f for _, f in self._plan)] if self._plan else None),
                          'f_start': cfg.f_start, 'f_stop': cfg.f_stop,
                          'speed_unit': cfg.speed_unit, 'ratio': cfg.ratio,
                          'points': cfg.points, 'direction': cfg.direction,
                          'settle_steps': cfg.settle_steps,
                          'average_steps': cfg.average_steps},
                'sim_parameters': dict(cfg.sim_values),
                'model_values': self._model_values,
                'mode': cfg.mode,
                'tick_plan': ([list(t) for t in tick_plan(cfg.settle_steps, cfg.average_steps)]
                              if cfg.mode == 'stepped' else
                              [[getattr(self, '_tick_steps', None),
                                (cfg.settle_steps + cfg.average_steps)
                                // (getattr(self, '_tick_steps', None) or 1)]]),
            },
            'timing': {'wall_time_s': round(wall, 3),
                       'setup_wall_s': (round(self._t_swept - self._t0, 3)
                                        if self._t_swept else None),
                       'sweep_wall_s': (round(time.monotonic() - self._t_swept, 3)
                                        if self._t_swept else None),
                       'point_wall_mean_s': (round(float(np.mean(self._point_walls)), 6)
                                             if self._point_walls else None),
                       'sim_steps': self._sim_steps,
                       'sim_time_s': self._sim_steps * (self._dt or 0.0)},
        })
        self._summary = summary
        text = json.dumps(summary, indent=2, default=float) + '\n'
        try:
            atomic_write_text(cfg.json_path, text)
        except OSError as exc:
            self.get_logger().error(f'cannot write {cfg.json_path}: {exc}')
        if restore_ok and self.context.ok():
            self._pub_summary.publish(String(data=text))
            self._publish_diagnostics(len(rows), len(self._plan))
        jumps = ', '.join(f'{d} {len(j)}' for d, j in summary['jumps'].items()) or 'none'
        text = (f'sweep {outcome}: {len(rows)}/{len(self._plan)} points in {wall:.1f} s wall '
                f'({cfg.csv_path}, {cfg.json_path}); jumps: {jumps}; multi-valued bands: '
                + format_bands(summary))
        # (rclpy refuses two severities from one call site)
        if outcome == 'done':
            self.get_logger().info(text)
        else:
            self.get_logger().warning(text)
        if self.get_parameter('exit_when_done').value and not self.exit_future.done():
            self.exit_future.set_result(outcome)


@dataclass
class _Call:
    """One ~/step call: ``ticks`` ticks of ``steps`` at mesh frequency ``f``."""
    point: int
    points: int
    direction: str
    f: float
    steps: int
    ticks: int
    first: bool          # the first call of its point (the speed changes)
    last: bool           # its last tick is the point's average window

    @property
    def label(self) -> str:
        return f'point {self.point + 1}/{self.points} ({self.direction} {self.f:.1f} Hz): '


class _Shutdown(Exception):
    """The context was shut down (a signal): end without any more ROS calls."""


class _StepFailed(Exception):
    """The sim answered ~/step with success=False (the message says why)."""


def main(args=None):
    rclpy.init(args=args)
    try:
        node = SweepNode()
    except ParameterError as err:
        print(f'sweep_node: error: {err}', file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    signalled = False
    try:
        # returns when the sweep ends (exit_when_done), or when a signal shuts the context down
        executor.spin_until_future_complete(node.exit_future)
    except (KeyboardInterrupt, ExternalShutdownException):
        signalled = True
    except RCLError:
        if node.context.ok():
            raise
        signalled = True
    signalled = signalled or not node.context.ok()
    try:
        if signalled:
            node.interrupt()
        else:
            node.flush()
    finally:
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown()
    if signalled and node.outcome != 'interrupted':
        return 0        # a node kept up after its sweeps (exit_when_done false) ends cleanly
    return node.exit_code


if __name__ == '__main__':
    sys.exit(main())
