"""
sweep_node: the rig operator. Speed sweeps of ``sim_node`` through its public ROS interface.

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

import sys
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.task import Future
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, String
from std_srvs.srv import Trigger

from ..common import interface as ifc
from ..common.files import atomic_write, atomic_write_text, os_error_text
from ..model.params import ParameterError
from ..response.sidefile import write_side_file
from ..sweep.results import CsvAppender, columns, summary_text
from ..sweep.run import EXIT_CODES, SweepRun
from ..sweep.settings import BY_NAME, PARAMETERS, SweepConfig, make_config
from .ros_params import NamesUnknownParameters, check_set, coerce_types, declare_table
from .sim_client import Shutdown, SimClient, SweepError, SweepStopped
from .startup import run_node
from .sweep_driver import SweepDriver

SRV_START = '~/start'
SRV_STOP = '~/stop'
#: Wall period of the watchdog that also wakes the executor for the sweep's waits.
WATCHDOG_S = 0.1


def point_message(row: dict) -> Float64MultiArray:
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label='sweep_point', size=ifc.POINT_SIZE,
                                          stride=ifc.POINT_SIZE)]
    msg.data = ifc.point_values(row)
    return msg


class SweepNode(NamesUnknownParameters, Node):
    """Runs sweeps on a sim node; see the module docstring."""

    def __init__(self, **kwargs):
        super().__init__('sweep_node', **kwargs)
        self._values = declare_table(self, PARAMETERS)
        self._mirroring = False
        self._state = 'idle'
        self.add_pre_set_parameters_callback(coerce_types(BY_NAME))
        self.add_on_set_parameters_callback(self._on_set)
        self.add_post_set_parameters_callback(self._after_set)
        # checked now, so that main exits 2 at once on a bad launch
        self._config = self.read_config()

        self._task = None
        self._stop = False
        self._outcome: str | None = None
        self._error: str | None = None
        self._run: SweepRun | None = None
        self._summary: dict | None = None
        self.exit_future = Future()
        self._sim: SimClient | None = None
        self._csv: CsvAppender | None = None

        # no QoS event handlers on the publishers: each is one more entity in every executor
        # wait, and the executor waits about twenty times a point
        quiet = PublisherEventCallbacks(use_default_callbacks=False)
        deep = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self._pub_odte = self.create_publisher(JointState, ifc.SWEEP_ODTE, deep,
                                               event_callbacks=quiet)
        self._pub_point = self.create_publisher(Float64MultiArray, ifc.SWEEP_POINT, deep,
                                                event_callbacks=quiet)
        self._pub_summary = self.create_publisher(String, ifc.SWEEP_SUMMARY, QoSProfile(
            depth=1, reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL), event_callbacks=quiet)
        self._pub_diag = self.create_publisher(DiagnosticArray, ifc.DIAGNOSTICS, 10,
                                               event_callbacks=quiet)
        self.create_service(Trigger, SRV_START, self._srv_start)
        self.create_service(Trigger, SRV_STOP, self._srv_stop)
        self._watchdog = self.create_timer(WATCHDOG_S, lambda: None)   # wakes the waits
        self._autostart_timer = None
        if self._values['autostart'] or self._values['running']:
            self._autostart_timer = self.create_timer(0.0, self._on_autostart)
        else:
            self.get_logger().info(f'ready: call {self.get_fully_qualified_name()}/start to '
                                   f'sweep {self._config.sim_node}')

    # ------------------------------------------------------------------ parameters
    def read_config(self) -> SweepConfig:
        return make_config(self._values, self.get_namespace())

    def _on_set(self, params) -> SetParametersResult:
        if self._mirroring:
            return SetParametersResult(successful=True)
        others = [p.name for p in params if p.name != 'running']
        if self._state == 'running' and others:
            return SetParametersResult(successful=False, reason=(
                f'{", ".join(others)}: a sweep is running; stop it first (~/stop, or running '
                'false)'))
        try:
            proposed = dict(self._values, **check_set(BY_NAME, params))
            if proposed['running'] and self._state != 'running':
                make_config(proposed, self.get_namespace())
        except ParameterError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _after_set(self, params) -> None:
        for p in params:
            if p.name in BY_NAME:
                self._values[p.name] = BY_NAME[p.name].coerce(p.value)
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
        if self._values['running'] == value or not self.context.ok():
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
        return list(self._run.rows) if self._run else []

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
        if cfg.csv_path.exists() and not cfg.overwrite:
            return False, (f'output_name: {cfg.csv_path} exists (set overwrite true to replace '
                           'it, or choose another output_name)')
        if self.executor is None:
            return False, 'the node is not on an executor'
        self._config = cfg
        self._stop = False
        self._state = 'running'
        self._outcome = None
        self._error = None
        self._summary = None
        self._task = self.executor.create_task(self._sweep(cfg))
        self._mirror_running(True)
        return True, f'sweep started: {cfg.sim_node}, results in {cfg.csv_path}'

    def _on_autostart(self):
        self.destroy_timer(self._autostart_timer)
        self._autostart_timer = None
        ok, msg = self.start()
        if not ok:
            self.get_logger().error(msg)
            if self._values['exit_when_done'] and not self.exit_future.done():
                self._outcome = 'bad_parameters'
                self.exit_future.set_result(self._outcome)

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
        response.message = f'stopping after {len(self.rows)} completed points'
        return response

    def flush(self, timeout_s: float = 1.0) -> None:
        """Give the result topics' readers a moment to acknowledge before the process ends."""
        from rclpy.duration import Duration
        for pub in (self._pub_point, self._pub_odte, self._pub_summary):
            pub.wait_for_all_acked(Duration(seconds=timeout_s))

    def interrupt(self) -> None:
        """End at a signal: keep what is measured and write the summary (no ROS calls)."""
        if self._state != 'running':
            return
        if self._task is not None and not self._task.done():
            self._task.cancel()
        self._finish('interrupted', 'interrupted by a signal', restore_ok=False)

    # ------------------------------------------------------------------ the sweep
    def _client(self, cfg: SweepConfig) -> SimClient:
        if self._sim is not None and self._sim.name != cfg.sim_node:
            self._sim.destroy()
            self._sim = None
        if self._sim is None:
            self._sim = SimClient(self, cfg.sim_node)
        self._sim.stop_requested = lambda: self._stop
        return self._sim

    async def _sweep(self, cfg: SweepConfig):
        self._run = run = SweepRun(cfg)
        log = self.get_logger()
        sim = self._client(cfg)
        sim.inbox.clear()
        sim.receiving = True
        try:
            self._csv = CsvAppender(cfg.csv_path, columns(cfg.analysis is not None))
        except OSError as exc:
            self._csv = None
            log.error(f'output_dir: cannot write {cfg.csv_path}: {os_error_text(exc)}')
            self._finish('failed', f'cannot write {cfg.csv_path}: {exc}', restore_ok=False)
            return
        driver = self._driver = SweepDriver(run, sim, self._emit, log)
        try:
            await driver.prepare()
            await (driver.sweep_live() if cfg.mode == 'live' else driver.sweep())
            outcome, error = 'done', None
        except Shutdown:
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
        driver.emit_stash()
        if outcome != 'done':
            log.error(f'sweep {outcome}: {error}; {len(run.rows)} completed points are in '
                      f'{cfg.csv_path}')
        if run.restore:
            try:
                self._stop = False
                driver.arm('point_timeout')
                sim.deadline = min(sim.deadline, time.monotonic() + 5.0)
                await driver.set(run.restore, '', 'the restore of its settings')
            except (SweepError, SweepStopped) as exc:
                log.warning(f'could not restore the sim settings {run.restore}: {exc}')
            except Exception:
                if self.context.ok():
                    raise
                self._finish('interrupted', 'interrupted by a signal', restore_ok=False)
                return
        self._finish(outcome, error)

    def _emit(self, row: dict, call, end_time, publish: bool = True) -> None:
        self._run.rows.append(row)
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
        cfg = self._run.cfg if self._run else self._config
        status = DiagnosticStatus(
            level=level, name=f'{self.get_fully_qualified_name()}: sweep',
            hardware_id='gear_rig_sim', message=msg,
            values=[KeyValue(key=k, value=str(v)) for k, v in (
                ('state', st), ('progress_percent', f'{pct:.2f}'), ('points_done', done),
                ('points_planned', n), ('direction', direction),
                ('mesh_frequency_hz', f'{f:.6g}'), ('odte_m', f'{odte:.6e}'),
                ('sim_node', cfg.sim_node), ('csv', str(cfg.csv_path)))])
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [status]
        self._pub_diag.publish(arr)

    # ------------------------------------------------------------------ the end
    def _finish(self, outcome: str, error: str | None, restore_ok: bool = True) -> None:
        if self._state != 'running':
            return
        run, cfg = self._run, self._run.cfg
        self._outcome, self._error = outcome, error
        self._state = outcome
        if self._sim is not None:
            self._sim.receiving = False
        self._mirror_running(False)
        if self._csv is not None:
            if run.stash is not None:
                self._driver.emit_stash(publish=restore_ok and self.context.ok())
            self._csv.close()
        summary = self._summary = run.summary(outcome, error)
        text = summary_text(summary)
        try:
            atomic_write_text(cfg.json_path, text)
            if cfg.analysis is not None and run.model is not None:
                atomic_write(cfg.side_path, lambda p: write_side_file(
                    p, run.rows, run.side, cfg.analysis, run.teeth, run.model.dt))
        except OSError as exc:
            self.get_logger().error(f'output_dir: cannot write the summary or the side file '
                                    f'in {cfg.output_dir}: {os_error_text(exc)}')
        if restore_ok and self.context.ok():
            self._pub_summary.publish(String(data=text))
            self._publish_diagnostics(len(run.rows), len(run.plan))
        line = run.report(outcome, summary)
        # (rclpy refuses two severities from one call site)
        if outcome == 'done':
            self.get_logger().info(line)
        else:
            self.get_logger().warning(line)
        if self._values['exit_when_done'] and not self.exit_future.done():
            self.exit_future.set_result(outcome)


def main(args=None):
    def finish(node, signalled, executor):
        if signalled:
            node.interrupt()
            # a node kept up after its sweeps (exit_when_done false) ends cleanly
            return node.exit_code if node.outcome == 'interrupted' else 0
        node.flush()
        return node.exit_code

    return run_node('sweep_node', 'sweep_node', SweepNode, args,
                    done=lambda node: node.exit_future.done(), finish=finish)


if __name__ == '__main__':
    sys.exit(main())
