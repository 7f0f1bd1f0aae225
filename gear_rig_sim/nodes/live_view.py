"""
live_view: the running rig in Rerun, through the same mapping and blueprint as ``replay``.

    ros2 run gear_rig_sim live_view --spawn                       # a native viewer on 127.0.0.1
    ros2 run gear_rig_sim live_view --connect [URL]               # a viewer that is running
    ros2 run gear_rig_sim live_view --serve-web                   # a browser on a headless box
    ros2 run gear_rig_sim live_view --save run.rrd                # a file (combines with any)

It subscribes to the sim's topics (``dte_bundle``, the sim's ``dte_batch`` messages a few at a
time, and the JointState topics, as serialized bytes decoded with
:mod:`gear_rig_sim.common.cdr`), the sweep's ``sweep/odte`` and the sim node's
``/parameter_events``, and every ``--flush-period`` logs what arrived through
:class:`gear_rig_sim.viz.rerun_map.RigMap` (columns, not one call a sample). The rig's topics
are read by a hidden node that no executor waits on: DDS keeps their messages (up to 1000 a
topic) until a timer takes them all every INTAKE_PERIOD, so a tick costs the node no executor
turn. The timeline is sim time. When the DTE arrives faster than
``--max-dte-rate`` samples per wall second (the sim's fast mode, ``real_time_factor`` 0), it is
logged as the min and max of every k steps, k a power of two, and the node says so (a log line
and ``/events/view``); at real time with the default tick everything is logged.

Exit codes: 0 on SIGINT/SIGTERM; 2 bad input (one line naming it); 3 the viewer was lost or
never reachable and ``--on-viewer-lost exit`` was given (with ``retry``, the default, the node
says so once, keeps logging to ``--save`` and reconnects when the viewer is back).
"""
from __future__ import annotations

import argparse
import ipaddress
import math
import os
import sys
import time
from pathlib import Path

from ..viz import viewer as V

V.quiet_sdk_logging()        # before rerun is imported anywhere

from rcl_interfaces.msg import ParameterEvent  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter_client import AsyncParameterClient  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_parameter_events  # noqa: E402
from rclpy.utilities import remove_ros_args  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402

from ..common import interface as ifc  # noqa: E402
from ..common.cdr import float64_multiarray_header  # noqa: E402
from ..viz.rerun_map import (APP_ID, RigMap, Streams, blueprint, odte_rows_from_bytes,  # noqa
                             parameter_changes, parameter_value)
from .startup import EXIT_BAD_INPUT, run_node  # noqa: E402

PROG = 'live_view'
EXIT_VIEWER_LOST = 3
#: gear animation frames per wall second at most
MAX_GEAR_FPS = 100
#: wall seconds between two takes of the rig's queued messages (at most 1000 a topic wait)
INTAKE_PERIOD = 0.02


def _namespace(text: str) -> str:
    text = text.strip('/')
    return '/' + text if text else ''


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=PROG, description='Show the running gear rig in Rerun (the layout of replay).',
        epilog='ROS arguments go after --ros-args. Exit codes: 0 stopped by a signal, 2 bad '
        'input, 3 viewer lost or unreachable with --on-viewer-lost exit.')
    target = p.add_mutually_exclusive_group()
    target.add_argument('--spawn', action='store_true',
                        help='start a native viewer (its server on --bind:--port)')
    target.add_argument('--connect', nargs='?', const=V.grpc_url('127.0.0.1', V.DEFAULT_GRPC_PORT),
                        metavar='URL', help='stream to a running viewer or server '
                        '(default %(const)s)')
    target.add_argument('--serve-web', action='store_true',
                        help="host Rerun's web viewer (HTTP on --bind:--web-port, its gRPC "
                        'server on --bind:--port) for a browser')
    p.add_argument('--save', metavar='FILE.rrd', help='write the same stream to a file')
    p.add_argument('--bind', default='127.0.0.1',
                   help='address the servers of --spawn / --serve-web listen on (default '
                   '%(default)s: this machine only; 0.0.0.0 opens them to the network)')
    p.add_argument('--port', type=int, default=V.DEFAULT_GRPC_PORT,
                   help='gRPC port of --spawn / --serve-web (default %(default)s)')
    p.add_argument('--web-port', type=int, default=V.DEFAULT_WEB_PORT,
                   help='HTTP port of --serve-web (default %(default)s)')
    p.add_argument('--memory-limit', default='2GiB',
                   help="the spawned viewer's memory limit; it drops the oldest data beyond it "
                   '(default %(default)s; e.g. 25%%)')
    p.add_argument('--server-memory-limit', default='512MiB',
                   help='what the gRPC server of --spawn / --serve-web buffers for viewers that '
                   'connect late (default %(default)s)')
    p.add_argument('--on-viewer-lost', choices=('retry', 'exit'), default='retry',
                   help='viewer gone or not there: say so once and reconnect when it is back '
                   '(retry, default), or exit with code 3 (exit)')
    p.add_argument('--sim-namespace', default='', help="namespace of the sim node ('' = root)")
    p.add_argument('--sim-node', default='sim_node', help='name of the sim node (default '
                   '%(default)s)')
    p.add_argument('--sweep-namespace', default='', help='namespace of the sweep node')
    p.add_argument('--teeth', type=int, default=None, help="teeth per gear in the animation "
                   "(default: the sim's gear1_teeth, 50 until it is known)")
    p.add_argument('--max-dte-rate', type=float, default=200_000.0,
                   help='DTE points logged per wall second at most; above it the DTE is logged '
                   'as the min and max of every k steps (default %(default)g)')
    p.add_argument('--flush-period', type=float, default=0.1,
                   help='wall seconds between two logging passes (default %(default)s)')
    p.add_argument('--nice', type=int, default=10,
                   help='lower this process\'s CPU priority by this much, so that on a busy '
                   'machine the sim gets the CPU first and the view falls behind instead (0 = '
                   'no change; default %(default)s)')
    p.add_argument('--reliable', action='store_true',
                   help='subscribe reliably (the sim then handles acknowledgements and resends '
                   'for the view; default: best effort, a lost batch is marked in the view)')
    p.add_argument('--recording-id', default=None,
                   help='Rerun recording id (default live_<sim node>_<start time>)')
    return p


class Options:
    """The checked non-ROS options; ``error`` is one line naming the bad input, or None."""

    def __init__(self, argv):
        ns = build_parser().parse_args(argv)
        self.__dict__.update(vars(ns))
        self.error = self._check()

    def _check(self):
        if not (self.spawn or self.connect or self.serve_web or self.save):
            return 'nothing to show to: give --spawn, --connect [URL], --serve-web or --save FILE'
        try:
            ipaddress.ip_address(self.bind)
        except ValueError:
            return f'--bind {self.bind}: not an IP address'
        for name in ('port', 'web_port'):
            if not 0 < getattr(self, name) < 65536:
                return f'--{name.replace("_", "-")} {getattr(self, name)}: not a TCP port'
        if self.connect:
            try:
                V.url_address(self.connect)
            except ValueError as exc:
                return f'--connect: {exc}'
        if self.teeth is not None and self.teeth < 1:
            return f'--teeth {self.teeth}: needs at least 1 tooth per gear'
        if not self.max_dte_rate > 0:
            return f'--max-dte-rate {self.max_dte_rate}: must be positive'
        if not 0 <= self.nice <= 19:
            return f'--nice {self.nice}: must be in 0..19'
        if not 0 < self.flush_period <= 10:
            return f'--flush-period {self.flush_period}: must be in (0, 10] s'
        if self.save:
            try:
                with open(self.save, 'wb'):
                    pass
            except OSError as exc:
                return f'--save {self.save}: cannot write ({exc.strerror or exc})'
        return None


class LiveView(Node):
    """Subscribes to the rig, logs to Rerun; ``exit_code`` is set when it must stop."""

    def __init__(self, opts: Options, **kwargs):
        super().__init__('live_view', **kwargs)
        import rerun as rr
        self.rr = rr
        self.opts = opts
        self.exit_code = None
        ns = _namespace(opts.sim_namespace)
        self.sim_fqn = f'{ns}/{opts.sim_node}'
        sweep = _namespace(opts.sweep_namespace)
        self.recording_id = opts.recording_id or \
            f'live_{opts.sim_node}_{time.strftime("%Y%m%d_%H%M%S")}'
        self.streams = Streams()
        self.map = RigMap(self.streams, teeth=opts.teeth or 50, node=self.sim_fqn)
        self.map.gap_notes = False               # reported once a second by _second
        self._lost_reported = 0
        self._lost_logged_at = -1e9
        self._bp_kinds = (False, False)
        self.streams.blueprint(self._blueprint())
        self.file_rec = None
        if opts.save:
            self.file_rec = self._new_stream()
            self.file_rec.set_sinks(rr.FileSink(opts.save))
            self.streams.add(self.file_rec)
        self.process = None
        self.link = None
        url = opts.connect
        if opts.spawn or opts.serve_web:
            host = V.connect_host(opts.bind)
            url = V.grpc_url(host, opts.port)
            if V.port_open(host, opts.port):
                raise ValueError(f'--port {opts.port}: something already listens there')
            log_path = None
            if opts.spawn:
                self.process = V.spawn_viewer(opts.bind, opts.port, opts.memory_limit,
                                              opts.server_memory_limit, log_path)
            else:
                self.process = V.serve_web(opts.bind, opts.port, opts.web_port,
                                           opts.server_memory_limit, log_path)
            if not self.process.wait_listening(host, opts.port):
                code = self.process.proc.poll()
                self.process.stop()
                raise ValueError(f'the {self.process.what} did not start listening on '
                                 f'{opts.bind}:{opts.port}'
                                 + (f' (it exited with {code})' if code is not None else ''))
            if opts.serve_web:
                self.get_logger().info(
                    f'web viewer at http://{V.connect_host(opts.bind)}:{opts.web_port}/?url='
                    f'{url.replace(":", "%3A").replace("/", "%2F").replace("+", "%2B")}'
                    + (' (open to the network: --bind ' + opts.bind + ')'
                       if opts.bind not in ('127.0.0.1', '::1') else ''))
        if url:
            self.link = V.ViewerLink(url, self.streams, self._grpc_stream, self._viewer_note,
                                     self.process)

        # queues filled by the intake timer, emptied by the flush timer
        self._q = {k: [] for k in (ifc.DTE_BUNDLE, ifc.JOINT_STATES, ifc.MESH_STATE,
                                   ifc.CLUTCH_ENGAGED, ifc.SWEEP_ODTE)}
        self._readers = []
        self._intake = self._intake_node()
        self._events: list = []
        # best effort by default: a reliable reader costs the sim acknowledgements, and
        # resends whenever the (niced) view falls behind; lost batches show in /events/view
        deep = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE if opts.reliable
                          else ReliabilityPolicy.BEST_EFFORT)
        for kind, mtype, topic in (
                (ifc.DTE_BUNDLE, Float64MultiArray, f'{ns}/{ifc.DTE_BUNDLE}'),
                (ifc.JOINT_STATES, JointState, f'{ns}/{ifc.JOINT_STATES}'),
                (ifc.MESH_STATE, JointState, f'{ns}/{ifc.MESH_STATE}'),
                (ifc.CLUTCH_ENGAGED, JointState, f'{ns}/{ifc.CLUTCH_ENGAGED}'),
                (ifc.SWEEP_ODTE, JointState, f'{sweep}/{ifc.SWEEP_ODTE}')):
            self._subscribe(kind, mtype, topic, deep)
        self.create_subscription(ParameterEvent, '/parameter_events', self._on_event,
                                 qos_profile_parameter_events)
        self._params = AsyncParameterClient(self, self.sim_fqn)
        self._params_state = 'wanted'
        # decimation
        self.k = 1
        self._window = (time.monotonic(), 0)
        self._wall0 = time.monotonic()
        self._samples = 0
        self._logged = 0
        self._last_flush = time.monotonic()
        self._started = False
        self.create_timer(INTAKE_PERIOD, self.take_queued)
        self.create_timer(opts.flush_period, self.flush)
        self.create_timer(1.0, self._second)
        if self.link is not None:
            self._check_link()
        self.get_logger().info(
            f'live view of {self.sim_fqn}: ' + ', '.join(
                x for x in (f'viewer {url}' if url else '', f'file {opts.save}'
                            if opts.save else '') if x)
            + f'; DTE in full up to {opts.max_dte_rate:g} samples/s, then min/max per bin')

    # ------------------------------------------------------------------ streams
    def _new_stream(self):
        rec = self.rr.RecordingStream(APP_ID, recording_id=self.recording_id)
        rec.set_log_time_enabled(False)
        rec.set_log_tick_enabled(False)
        return rec

    def _grpc_stream(self, url):
        rec = self._new_stream()
        rec.set_sinks(self.rr.GrpcSink(url))
        return rec

    def _blueprint(self):
        return blueprint(self.map.has_sweep, True, None, self.map.has_clutch)

    def _viewer_note(self, text):
        if 'lost' in text or text.startswith('no viewer'):
            mode = self.opts.on_viewer_lost
            suffix = ('; exiting with code 3 (--on-viewer-lost exit)' if mode == 'exit' else
                      '; still logging' + (f' to {self.opts.save}' if self.opts.save else '')
                      + ', reconnecting when it is back (--on-viewer-lost retry)')
            self.get_logger().warning(text + suffix)
            self.map.note(self.map.last_time, text + suffix, 'WARN')
        else:
            self.get_logger().info(text)
            self.map.note(self.map.last_time, text)

    def _check_link(self):
        state = self.link.check()
        if state == 'lost' and self.opts.on_viewer_lost == 'exit':
            self.exit_code = EXIT_VIEWER_LOST
        elif state == 'connected':
            self.map.refresh(self.map.last_time)

    # ------------------------------------------------------------------ callbacks
    def _intake_node(self) -> Node:
        """
        Return the hidden node that holds the rig's readers and that no executor spins.

        An executor turn per message (it rebuilds and waits on its wait set) costs far more
        than the message, and the fast-mode sim sends about 3000 a second on these topics.
        The node ignores the process's ROS arguments (a ``__node`` remap would otherwise name
        it like this one); the topics are resolved, remaps included, by this node instead.
        """
        return Node(f'_{self.get_name()}_intake', namespace=self.get_namespace(),
                    context=self.context, use_global_arguments=False, enable_rosout=False,
                    start_parameter_services=False)

    def _subscribe(self, kind, mtype, topic, qos):
        """Read ``topic`` as serialized bytes on the intake node, for ``take_queued``."""
        sub = self._intake.create_subscription(mtype, self.resolve_topic_name(topic),
                                               lambda raw: None, qos, raw=True)
        self._readers.append((sub, mtype, self._q[kind]))

    def take_queued(self):
        """Move every message the rig's readers hold into the queues, without a wait."""
        for sub, mtype, queue in self._readers:
            with sub.handle:
                take = sub.handle.take_message
                while (taken := take(mtype, True)) is not None:
                    queue.append(taken[0])

    def _on_event(self, event):
        changes = parameter_changes(event, self.sim_fqn)
        if changes:
            self._events.append(changes)

    def _params_done(self, names):
        def done(future):
            try:
                values = future.result().values
            except Exception:                     # the sim went away between the two calls
                self._params_state = 'wanted'
                return
            current = {n: parameter_value(v) for n, v in zip(names, values)}
            self.map.parameter_values(self.map.last_time, current)
            self.get_logger().info(f'read {len(current)} parameters of {self.sim_fqn}')
            self._apply_teeth()
            self._params_state = 'done'
        return done

    def _listed(self, future):
        try:
            names = list(future.result().result.names)
        except Exception:
            self._params_state = 'wanted'
            return
        self._params.get_parameters(names, callback=self._params_done(names))

    def _apply_teeth(self):
        teeth = self.map.params.get('gear1_teeth')
        if self.opts.teeth is None and isinstance(teeth, int) and teeth >= 1:
            self.map.set_teeth(teeth)

    # ------------------------------------------------------------------ timers
    def _ask_parameters(self):
        if self._params_state == 'wanted' and self._params.services_are_ready():
            self._params_state = 'asked'
            self._params.list_parameters(callback=self._listed)

    def _second(self):
        self._ask_parameters()
        now = time.monotonic()
        w0, n0 = self._window
        if now - w0 >= 1.0:
            self._decimation((self._samples - n0) / (now - w0))
            self._window = (now, self._samples)
        lost = self.map.lost_batches - self._lost_reported
        if lost > 0:
            self._lost_reported = self.map.lost_batches
            text = (f'{lost} dte_batch messages not received in the last second (the view '
                    f'fell behind the sim; {self.map.lost_batches} in all): the DTE has gaps '
                    'there, the sim and a recorder are not affected')
            self.map.note(self.map.last_time, text, 'WARN')
            if now - self._lost_logged_at >= 10.0:    # the log says it at most every 10 s
                self._lost_logged_at = now
                self.get_logger().warning(text)
        if self.link is not None:
            self._check_link()

    def _decimation(self, rate: float):
        """
        Set k, the decimation factor, for an input of ``rate`` DTE samples per wall second.

        k is a power of two, so that the min/max pairs stay within --max-dte-rate; it steps down
        only with 25 % headroom.
        """
        budget = self.opts.max_dte_rate
        if rate <= 0:                             # paused or gone: keep what it was
            return
        k = 1 if rate <= budget else 2 ** math.ceil(math.log2(2.0 * rate / budget))
        if k < self.k and (rate if k == 1 else 2.0 * rate / k) > 0.75 * budget:
            k = self.k                            # step down only with 25 % headroom
        if k == self.k:
            return
        self.k = k
        if k == 1:
            text = (f'DTE logged at full rate again ({rate:,.0f} samples/s wall, within '
                    f'--max-dte-rate {budget:,.0f})')
        else:
            text = (f'DTE decimated for the view: the min and the max of every {k} steps '
                    f'(it arrives at {rate:,.0f} samples/s wall, more than --max-dte-rate '
                    f'{budget:,.0f}; about {2 * rate / k:,.0f} points/s logged, peaks kept)')
        self.get_logger().info(text)
        self.map.note(self.map.last_time, text)

    def flush(self):
        """Log everything queued since the last pass."""
        self._ask_parameters()
        q = {}
        self.take_queued()
        for kind, queue in self._q.items():
            if queue:
                q[kind] = queue[:]
                queue.clear()
        events, self._events = self._events, []
        now = time.monotonic()
        wall = now - self._last_flush
        self._last_flush = now
        m = self.map
        try:
            for changes in events:
                m.parameter_event(m.last_time, changes)
                if any(n == 'gear1_teeth' for n, _ in changes):
                    self._apply_teeth()
            for kind in (ifc.JOINT_STATES, ifc.CLUTCH_ENGAGED, ifc.MESH_STATE):
                if kind in q:
                    m.joint_state_bytes(kind, q[kind])
            raws = q.get(ifc.DTE_BUNDLE)
            if raws and not self._started:
                self._started = True
                first = float64_multiarray_header(raws[0])
                if first is not None and len(first[2]) >= ifc.DTE_HEADER_SIZE:
                    h = first[2]
                    self.get_logger().info(f'receiving {self.sim_fqn}: first dte_batch at tick '
                                           f'{int(h[ifc.H_SEQUENCE])}')
                    m.note(h[ifc.H_FIRST_TIME], f'live view of {self.sim_fqn} from tick '
                           f'{int(h[ifc.H_SEQUENCE])}: DTE logged at full rate up to '
                           f'{self.opts.max_dte_rate:,.0f} samples/s wall, beyond that the min '
                           'and max of every k steps')
            if raws:
                frames = max(1, int(math.ceil(MAX_GEAR_FPS * max(wall, 1e-3))))
                self._logged += m.dte_batch_bytes(raws, bundles=True, minmax=self.k,
                                                  max_frames=frames)
                self._samples = m.samples_in
            if ifc.SWEEP_ODTE in q:
                m.odte(odte_rows_from_bytes(q[ifc.SWEEP_ODTE]))
            kinds = (m.has_sweep, m.has_clutch)
            if kinds != self._bp_kinds:
                self._bp_kinds = kinds
                self.streams.blueprint(self._blueprint())
        except RuntimeError as exc:               # the SDK refusing a call: say it, go on
            self.get_logger().error(f'logging failed: {" ".join(str(exc).split())[:200]}')

    # ------------------------------------------------------------------ shut down
    def destroy_node(self):
        self._intake.destroy_node()
        super().destroy_node()

    def close(self):
        self.flush()
        if self.link is not None:
            self.link.close()
        if self.file_rec is not None:
            try:
                self.file_rec.flush(timeout_sec=30.0)
            except RuntimeError as exc:
                self.get_logger().error(f'--save {self.opts.save}: {exc}')
            self.file_rec.disconnect()
        if self.process is not None and self.opts.serve_web:
            self.process.stop()                   # the web viewer's server ends with the node
        wall = time.monotonic() - self._wall0
        self.get_logger().info(
            f'stopped after {wall:.1f} s: {self._samples} DTE samples in, {self._logged} '
            f'points logged, {self.map.lost_batches} batches lost'
            + (f', viewer lost {self.link.losses} time(s)' if self.link and self.link.losses
               else ''))


def main(args=None):
    argv = list(sys.argv if args is None else args)
    own = remove_ros_args(argv)[1:]
    try:
        opts = Options(own)
    except SystemExit as exc:                     # argparse: usage and its error, code 2
        return int(exc.code or 0)
    if opts.error:
        print(f'{PROG}: error: {opts.error}', file=sys.stderr)
        return EXIT_BAD_INPUT
    if opts.save:
        Path(opts.save).unlink(missing_ok=True)   # written by the FileSink from the start
    if opts.nice > 0:
        os.nice(opts.nice)                        # before any thread exists: they all inherit

    def finish(node, signalled, executor):
        node.close()
        return node.exit_code if node.exit_code is not None else 0

    return run_node(PROG, 'live_view', lambda: LiveView(opts), argv,
                    done=lambda node: node.exit_code is not None, finish=finish)


if __name__ == '__main__':
    sys.exit(main())
