"""
The one start-up and shut-down path of every node process.

:func:`run_node` is each node's ``main``. Before rclpy parses anything it checks the
``--params-file`` and ``-p`` arguments itself, so a missing or malformed params file, a params
file without a section for this node, or a ``-p`` value that is not YAML is one line naming the
input and the reason, and exit 2. The node's constructor then checks every override against its
parameter table (``ros_params.check_overrides``): unknown names, wrong types and bad values are
the same one line and exit 2, never an rclpy traceback.

SIGINT and SIGTERM only set a flag (rclpy's own handlers are not installed), so a signal never
lands in the middle of a callback; the node is asked to finish between two executor turns.
"""
from __future__ import annotations

import re
import signal
import sys
from pathlib import Path

import rclpy
import yaml
from rclpy._rclpy_pybind11 import RCLError
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions

from ..model.params import ParameterError

EXIT_BAD_INPUT = 2


class StartupError(Exception):
    """A bad launch input: ``what`` names it, ``reason`` says why."""

    def __init__(self, what: str, reason: str):
        super().__init__(f'{what}: {reason}')
        self.what = what
        self.reason = reason


def _ros_args(argv: list[str]) -> list[str]:
    """Return the arguments inside ``--ros-args ... [--]`` blocks."""
    out, inside = [], False
    for a in argv:
        if a == '--ros-args':
            inside = True
        elif a == '--' and inside:
            inside = False
        elif inside:
            out.append(a)
    return out


def _section_matches(key: str, fqn: str) -> bool:
    """Whether a params-file top-level key applies to the node ``fqn`` (rcl's wildcards)."""
    pattern = re.escape(key.strip('/')).replace(r'\*\*', '.*').replace(r'\*', '[^/]*')
    return re.fullmatch(pattern, fqn.strip('/')) is not None


def check_launch_arguments(node_name: str, argv: list[str]) -> None:
    """Check params files and ``-p`` values before rcl does; raise :class:`StartupError`."""
    args = _ros_args(argv)
    name, ns = node_name, '/'
    files, params = [], []
    i = 0
    while i < len(args):
        a = args[i]
        nxt = args[i + 1] if i + 1 < len(args) else None
        if a == '--params-file':
            if nxt is None:
                raise StartupError('--params-file', 'needs a file name')
            files.append(nxt)
            i += 1
        elif a in ('-p', '--param'):
            if nxt is None or ':=' not in nxt:
                raise StartupError(a, f'{nxt!r} is not NAME:=VALUE')
            params.append(nxt)
            i += 1
        elif a in ('-r', '--remap') and nxt is not None:
            if nxt.startswith('__node:='):
                name = nxt.split(':=', 1)[1]
            elif nxt.startswith('__ns:='):
                ns = nxt.split(':=', 1)[1] or '/'
            i += 1
        i += 1
    fqn = ns.rstrip('/') + '/' + name
    for text in params:
        pname, raw = text.split(':=', 1)
        try:
            yaml.safe_load(raw)
        except yaml.YAMLError as exc:
            raise StartupError(f'-p {pname}', f'{raw!r} is not a YAML value '
                               f'({_first_line(exc)})') from None
    for f in files:
        path = Path(f)
        try:
            text = path.read_text()
        except OSError as exc:
            raise StartupError(f'--params-file {f}', exc.strerror or str(exc)) from None
        try:
            doc = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise StartupError(f'--params-file {f}', f'not valid YAML ({_first_line(exc)})') \
                from None
        if not isinstance(doc, dict) or not all(
                isinstance(v, dict) and 'ros__parameters' in v for v in doc.values()):
            raise StartupError(f'--params-file {f}', 'expected node names, each with a '
                               'ros__parameters mapping')
        if not any(_section_matches(str(k), fqn) for k in doc):
            raise StartupError(f'--params-file {f}', f'has no section for {fqn} (it has '
                               f'{", ".join(map(str, doc))})')


def _first_line(exc) -> str:
    return ' '.join(str(exc).split())[:200]


def _rcl_reason(exc: Exception) -> str:
    """Return rcl's own complaint in one line (what it says before its source locations)."""
    text = ' '.join(str(exc).split())
    text = text.removeprefix('failed to initialize rcl: ')
    return text.split(', at /')[0]


def run_node(prog: str, node_name: str, factory, args=None, *, done=None, finish=None) -> int:
    """
    Start rclpy and the node ``factory()``, spin until a signal or ``done(node)``, shut down.

    ``finish(node, signalled, executor)`` runs between the last executor turn and the node's
    destruction and returns the exit code (default 0). Bad launch input exits 2 with one line
    on stderr.
    """
    argv = list(sys.argv if args is None else args)
    try:
        check_launch_arguments(node_name, argv)
    except StartupError as exc:
        print(f'{prog}: error: {exc}', file=sys.stderr)
        return EXIT_BAD_INPUT
    stop: list[int] = []

    def request_stop(signum, frame):
        stop.append(signum)

    try:
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    except RCLError as exc:
        print(f'{prog}: error: {_rcl_reason(exc)}', file=sys.stderr)
        return EXIT_BAD_INPUT
    previous = {s: signal.signal(s, request_stop) for s in (signal.SIGINT, signal.SIGTERM)}
    node = None
    executor = SingleThreadedExecutor()
    try:
        try:
            node = factory()
        except ParameterError as exc:
            print(f'{prog}: error: {exc.name}: {exc.reason}', file=sys.stderr)
            return EXIT_BAD_INPUT
        except (ParameterException, ValueError, TypeError) as exc:
            print(f'{prog}: error: {_first_line(exc)}', file=sys.stderr)
            return EXIT_BAD_INPUT
        executor.add_node(node)
        try:
            while not stop and rclpy.ok() and not (done and done(node)):
                executor.spin_once(timeout_sec=0.1)
        except ExternalShutdownException:
            pass
        return finish(node, bool(stop) or not rclpy.ok(), executor) if finish else 0
    finally:
        if node is not None:
            executor.remove_node(node)
            node.destroy_node()
        executor.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown()
        for s, h in previous.items():
            signal.signal(s, h)
