"""
sim_node: the gear rig as a ROS 2 node.

The node holds no physics: it advances :class:`gear_rig_sim.model.rig.Rig` (the compiled core)
in fixed ticks of ``steps_per_tick`` integration steps, paced against the wall clock at
``real_time_factor`` (0 runs as fast as the machine allows), and publishes what the core
observes (the messages are built in ``sim_messages.py``).
Parameter changes are validated by the model's own table, then take effect at the next tick
boundary; the tick that first ran with them carries the new revision in its ``dte_batch`` header.
Topics, the ``dte_batch`` layout and the services are listed in
:mod:`gear_rig_sim.common.interface`.
"""
from __future__ import annotations

import sys
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from ..common import interface as ifc
from ..model import kernel as K
from ..model.gear_pair import GearPair, coarse_step_warning, pack, validate
from ..model.metrics import new_accumulator
from ..model.params import BY_NAME, PARAMETERS, ParameterError
from ..model.rig import NumericalFault, Rig
from .ros_params import NamesUnknownParameters, check_set, coerce_types, declare_table
from .sim_messages import (DteBundle, SimStatus, diagnostics_message, dte_batch_message,
                           stamp, state_messages)
from .startup import run_node

#: In fast mode one timer callback runs ticks for at most this long, so services and parameter
#: sets are served between slices.
FAST_SLICE_S = 0.005
#: At real time, at most this many overdue ticks are caught up in one callback.
MAX_CATCH_UP = 10
#: Wall period of the check for another node of the same name on the graph [s].
NAME_CHECK_S = 2.0


def check_node_values(values: dict) -> None:
    """Check the combinations the node adds to the model's own checks."""
    dt_ns = values['dt'] * 1e9
    if abs(dt_ns - round(dt_ns)) > 1e-3:
        raise ParameterError('dt', f'{values["dt"]:g} s must be a whole number of nanoseconds, '
                             'so that /clock advances exactly')


class SimNode(NamesUnknownParameters, Node):
    """
    The rig.

    Fixed-tick stepping, topics, live parameters, sim time, sim control and diagnostics.
    """

    def __init__(self, **kwargs):
        super().__init__('sim_node', **kwargs)
        # values from --params-file or -p bypass the callbacks: declare_table checks them by
        # the same table first, and validate adds the checks of combinations
        values = declare_table(self, PARAMETERS)
        values.update(validate(values))
        check_node_values(values)
        self._values = values
        self._revision = 0
        self._applied_revision = 0
        self._states_tick = -1
        self._pending: set[str] = set()
        self._last_change_tick = 0
        self._epoch = 0
        self._reinit_reason = 'start'
        self.add_pre_set_parameters_callback(coerce_types(BY_NAME))
        self.add_on_set_parameters_callback(self._validate)
        self.add_post_set_parameters_callback(self._accept)

        self._model = GearPair(dict(values), pack(values))
        self._rig = Rig(self._model)
        self._dte = np.empty(values['steps_per_tick'])
        self._acc = new_accumulator()
        self._obs = np.zeros(K.O_SIZE)
        self._tick = 0
        self._steps = 0
        self._sim_ns = 0
        self._fault: str | None = None
        self._overruns = 0
        self._window = self._new_window()

        # deep histories: a subscriber that falls briefly behind (a recorder on a loaded
        # machine) still gets every message
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self._pub_joints = self.create_publisher(JointState, ifc.JOINT_STATES, qos)
        self._pub_mesh = self.create_publisher(JointState, ifc.MESH_STATE, qos)
        self._pub_clutch = self.create_publisher(JointState, ifc.CLUTCH_STATES, qos)
        self._pub_engaged = self.create_publisher(JointState, ifc.CLUTCH_ENGAGED, qos)
        self._pub_dte = self.create_publisher(Float64MultiArray, ifc.DTE_BATCH, qos)
        # the same batches, a few a message, built only while something reads them
        self._pub_bundle = self.create_publisher(Float64MultiArray, ifc.DTE_BUNDLE, qos)
        self._bundle = DteBundle()
        self._bundle_wanted = False
        self._pub_clock = self.create_publisher(Clock, ifc.CLOCK, qos)
        self._pub_diag = self.create_publisher(DiagnosticArray, ifc.DIAGNOSTICS, qos)

        self.create_service(Trigger, ifc.SRV_PAUSE, self._srv_pause)
        self.create_service(Trigger, ifc.SRV_PLAY, self._srv_play)
        self.create_service(Trigger, ifc.SRV_STEP, self._srv_step)
        self.create_service(Trigger, ifc.SRV_RESET, self._srv_reset)

        self._tick_timer = None
        self._diag_timer = None
        self._name_clash = ''
        self._schedule()
        self._schedule_diagnostics()
        # a second node of this name (two sims launched alike) would interleave its batches
        # with ours on the same topics: watch the graph for it
        self._clash_timer = self.create_timer(NAME_CHECK_S, self._check_name_clash)
        self._publish_clock()
        self._warn_coarse_step()
        self.get_logger().info(
            f'rig ready: {values["clutch_config"]}, excitation {values["excitation"]}, '
            f'fm {values["mesh_frequency"]:g} Hz, tick {self.tick_seconds * 1e3:g} ms, '
            f'real_time_factor {values["real_time_factor"]:g}'
            + (' (paused)' if values['paused'] else ''))

    # ------------------------------------------------------------------ properties
    @property
    def tick_seconds(self) -> float:
        return self._values['steps_per_tick'] * self._values['dt']

    @property
    def tick(self) -> int:
        return self._tick

    @property
    def sim_time_ns(self) -> int:
        return self._sim_ns

    @property
    def fault(self) -> str | None:
        return self._fault

    @property
    def rig(self) -> Rig:
        return self._rig

    # ------------------------------------------------------------------ parameters
    def _validate(self, params: list[Parameter]) -> SetParametersResult:
        proposed = dict(self._values)
        try:
            changed = check_set(BY_NAME, params)
            if self._fault and changed.get('paused') is False:
                raise ParameterError('paused', 'the rig is stopped by a numerical fault; call '
                                     '~/reset first')
            proposed.update(changed)
            if set(changed) - {'mesh_frequency', 'speed_ramp_rate', 'paused', 'step_ticks',
                               'real_time_factor', 'diagnostics_period',
                               'fast_mode_publish_decimation'}:
                validate(proposed)
            check_node_values(proposed)
        except ParameterError as err:
            return SetParametersResult(successful=False, reason=str(err))
        return SetParametersResult(successful=True)

    def _accept(self, params: list[Parameter]) -> None:
        changed = [p.name for p in params if p.name in BY_NAME]
        if not changed:
            return
        for name in changed:
            self._values[name] = BY_NAME[name].coerce(self.get_parameter(name).value)
        self._revision += 1
        self._pending.update(changed)
        node_only = {'paused', 'real_time_factor', 'diagnostics_period'} & set(changed)
        if node_only:
            # pacing and pausing are not physics: they act at once, between ticks
            self._schedule()
            if 'diagnostics_period' in node_only:
                self._schedule_diagnostics()

    def _apply_pending(self) -> None:
        """Make accepted parameter changes effective: called only at a tick boundary."""
        if not self._pending:
            return
        pending, self._pending = self._pending, set()
        v = self._values
        model_changed = {n for n in pending if BY_NAME[n].group == 'model'} - {'mesh_frequency'}
        if model_changed:
            self._model = GearPair(dict(v), pack(v))
            self._rig.model = self._model
        if 'clutch_config' in pending:
            self._reinitialise('clutch_config changed to ' + v['clutch_config'])
        if 'mesh_frequency' in pending:
            self._rig.set_mesh_frequency(v['mesh_frequency'], ramp=v['speed_ramp_rate'] > 0)
        if 'steps_per_tick' in pending:
            self._dte = np.empty(v['steps_per_tick'])
        if 'steps_per_tick' in pending or 'dt' in pending:
            self._schedule()
        self._last_change_tick = self._tick + 1
        self._applied_revision = self._revision
        self.get_logger().info(f'revision {self._revision} ({", ".join(sorted(pending))}) '
                               f'in effect from tick {self._last_change_tick}')
        if {'mesh_frequency', 'dt'} & pending:
            self._warn_coarse_step()

    def _warn_coarse_step(self) -> None:
        text = coarse_step_warning(self._values['mesh_frequency'], self._values['dt'])
        if text:
            self.get_logger().warning(text)

    def _check_name_clash(self) -> None:
        me = (self.get_name(), self.get_namespace())
        n = sum(1 for name_ns in self.get_node_names_and_namespaces() if name_ns == me)
        clash = (f'{n - 1} other node(s) named {self.get_fully_qualified_name()} on the graph: '
                 'their topics and services mix with this one\'s') if n > 1 else ''
        if clash and not self._name_clash:
            self.get_logger().warning(clash)
        self._name_clash = clash

    def _reinitialise(self, reason: str) -> None:
        """Go back to static equilibrium at phase 0 at the current mesh frequency; time runs on."""
        self._rig.reinitialise(self._values['mesh_frequency'])
        self._epoch += 1
        self._reinit_reason = reason
        self._fault = None
        self.get_logger().info(f're-initialised to static equilibrium: {reason}')

    # ------------------------------------------------------------------ stepping
    def _schedule(self) -> None:
        self._send_bundle()                   # a pause or a new pace: nothing waits
        if self._tick_timer is not None:
            self.destroy_timer(self._tick_timer)
            self._tick_timer = None
        self._pace_origin = time.monotonic()
        self._pace_ticks = 0
        if self._values['paused']:
            return
        rtf = self._values['real_time_factor']
        period = 0.0 if rtf == 0 else self.tick_seconds / rtf
        self._tick_timer = self.create_timer(period, self._on_timer)

    def _on_timer(self) -> None:
        if self._values['paused'] or self._fault:
            return
        self._want_bundle()
        rtf = self._values['real_time_factor']
        if rtf == 0:
            end = time.monotonic() + FAST_SLICE_S
            while not self._fault and time.monotonic() < end and self.context.ok():
                self._run_tick()
                if self._pending:
                    break            # let the executor deliver what else is queued
            return
        due = int((time.monotonic() - self._pace_origin) * rtf / self.tick_seconds) + 1
        late = due - self._pace_ticks
        if late > 1:
            self._overruns += late - 1
            self._window['overruns'] += late - 1
        for _ in range(max(1, min(late, MAX_CATCH_UP))):
            self._run_tick()
            self._pace_ticks += 1
            if self._fault:
                break
        self._pace_ticks = max(self._pace_ticks, due)

    def _run_tick(self) -> bool:
        """One tick: apply pending changes, advance, publish. False on a numerical fault."""
        self._apply_pending()
        n = self._values['steps_per_tick']
        dt_ns = int(round(self._values['dt'] * 1e9))
        acc = self._acc
        try:
            tick = self._rig.advance(n, self._dte, acc)
        except NumericalFault as exc:
            # the rig rolled back to the tick's start: publish nothing of it and hold there
            self._fault = (f'{exc} (+{exc.steps_done} steps into tick {self._tick + 1}); '
                           'reset to recover')
            self.get_logger().error('numerical fault: ' + self._fault)
            self._send_bundle()
            self._publish_diagnostics()
            return False
        first_step = self._steps + 1
        first_ns = self._sim_ns + dt_ns
        self._tick += 1
        self._steps += n
        self._sim_ns += n * dt_ns
        self._publish_batch(first_step, first_ns, tick, acc)
        w = self._window
        w['steps'] += n
        w['separated'] += acc[K.A_SEPARATED]
        w['backside'] += acc[K.A_BACKSIDE]
        w['in_events'] += acc[K.A_IN_EVENTS]
        w['out_events'] += acc[K.A_OUT_EVENTS]
        w['ticks'] += 1
        decimation = self._values['fast_mode_publish_decimation'] \
            if self._values['real_time_factor'] == 0 else 1
        if self._tick % decimation == 0:
            self._publish_states()
            self._publish_clock()
        return True

    # ------------------------------------------------------------------ publishing
    def _publish_batch(self, first_step, first_ns, tick, acc):
        batch = dte_batch_message(
            sequence=self._tick, first_step=first_step, first_ns=first_ns,
            dt=self._values['dt'], tick=tick, revision=self._applied_revision,
            half_backlash=self._model.half_backlash, acc=acc, epoch=self._epoch,
            rig=self._rig, dte=self._dte[:tick.steps])
        self._pub_dte.publish(batch)
        if self._bundle_wanted:
            now = time.monotonic()
            self._bundle.add(batch, now)
            if self._bundle.due(now):
                self._send_bundle()

    def _want_bundle(self) -> None:
        """Gather batches into dte_bundle only while it has a reader."""
        self._bundle_wanted = self._pub_bundle.get_subscription_count() > 0
        if not self._bundle_wanted:
            self._send_bundle()

    def _send_bundle(self) -> None:
        """Publish the batches gathered so far as one dte_bundle (nothing if there are none)."""
        msg = self._bundle.take()
        if msg is not None:
            self._pub_bundle.publish(msg)

    def _publish_states(self) -> None:
        self._states_tick = self._tick
        K.observe(self._rig.y, self._rig.clock, self._model.p, self._obs)
        joints, mesh, clutch, engaged = state_messages(self._obs, self._model, self._sim_ns)
        self._pub_joints.publish(joints)
        self._pub_mesh.publish(mesh)
        self._pub_clutch.publish(clutch)
        self._pub_engaged.publish(engaged)

    def _publish_clock(self) -> None:
        self._pub_clock.publish(Clock(clock=stamp(self._sim_ns)))

    # ------------------------------------------------------------------ diagnostics
    def _new_window(self) -> dict:
        return {'wall': time.monotonic(), 'sim_ns': getattr(self, '_sim_ns', 0), 'steps': 0,
                'separated': 0.0, 'backside': 0.0, 'in_events': 0.0, 'out_events': 0.0,
                'overruns': 0, 'ticks': 0}

    def _schedule_diagnostics(self) -> None:
        if self._diag_timer is not None:
            self.destroy_timer(self._diag_timer)
            self._diag_timer = None
        period = self._values['diagnostics_period']
        if period > 0:
            self._diag_timer = self.create_timer(period, self._publish_diagnostics)

    def state_name(self) -> str:
        if self._fault:
            return 'fault'
        return 'paused' if self._values['paused'] else 'playing'

    def _publish_diagnostics(self) -> None:
        w, self._window = self._window, self._new_window()
        wall = max(time.monotonic() - w['wall'], 1e-9)
        K.observe(self._rig.y, self._rig.clock, self._model.p, self._obs)
        self._pub_diag.publish(diagnostics_message(SimStatus(
            name=self.get_fully_qualified_name(), state=self.state_name(), fault=self._fault,
            name_clash=self._name_clash, sim_ns=self._sim_ns, tick=self._tick,
            steps=self._steps, tick_seconds=self.tick_seconds, revision=self._revision,
            last_change_tick=self._last_change_tick, epoch=self._epoch,
            reinit_reason=self._reinit_reason, clock=self._rig.clock, values=self._values,
            obs=self._obs, model=self._model, window=w,
            achieved_rtf=(self._sim_ns - w['sim_ns']) * 1e-9 / wall,
            overruns_total=self._overruns)))

    # ------------------------------------------------------------------ sim control
    def _set_paused(self, paused: bool) -> SetParametersResult:
        return self.set_parameters([Parameter('paused', Parameter.Type.BOOL, paused)])[0]

    def _reply(self, response, status: str, text: str):
        response.success = status == ifc.REPLY_OK
        response.message = ifc.sim_reply(status, text, tick=self._tick, epoch=self._epoch)
        return response

    def _srv_pause(self, request, response):
        r = self._set_paused(True)
        if not r.successful:
            return self._reply(response, ifc.REPLY_REFUSED, r.reason)
        return self._reply(response, ifc.REPLY_OK, f'paused at tick {self._tick}')

    def _srv_play(self, request, response):
        if self._fault:
            return self._reply(response, ifc.REPLY_FAULT, f'fault: {self._fault}')
        r = self._set_paused(False)
        if not r.successful:
            return self._reply(response, ifc.REPLY_REFUSED, r.reason)
        return self._reply(response, ifc.REPLY_OK, f'playing from tick {self._tick}')

    def _srv_step(self, request, response):
        """Step ``step_ticks`` ticks, only while paused; answer once they are published."""
        if not self._values['paused']:
            return self._reply(response, ifc.REPLY_REFUSED,
                               'step needs the simulation paused (call ~/pause first)')
        if self._fault:
            return self._reply(response, ifc.REPLY_FAULT, f'fault: {self._fault}')
        n = self._values['step_ticks']
        self._want_bundle()
        for i in range(n):
            if not self._run_tick():
                return self._reply(response, ifc.REPLY_FAULT,
                                   f'fault after {i} of {n} ticks: {self._fault}')
        if self._states_tick != self._tick:
            self._publish_states()
            self._publish_clock()
        self._send_bundle()
        return self._reply(response, ifc.REPLY_OK, f'stepped {n} ticks to tick {self._tick}, '
                           f'sim time {self._sim_ns * 1e-9:.6f} s')

    def _srv_reset(self, request, response):
        self._send_bundle()
        self._apply_pending()
        self._reinitialise('reset')
        self._publish_states()
        self._publish_clock()
        self._publish_diagnostics()
        return self._reply(response, ifc.REPLY_OK, f'reset to static equilibrium at tick '
                           f'{self._tick} (epoch {self._epoch})')


def main(args=None):
    return run_node('sim_node', 'sim_node', SimNode, args)


if __name__ == '__main__':
    sys.exit(main())
