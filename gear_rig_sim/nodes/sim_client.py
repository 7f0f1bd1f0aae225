"""
A sim node seen from another process: its parameter services, sim control and dte_batch.

:class:`SimClient` is how ``sweep_node`` talks to ``sim_node``, and the only way: rclpy's
parameter client (the ``set_parameters_atomically`` / ``get_parameters`` services behind
``ros2 param``), the ``~/pause``, ``~/step`` and ``~/reset`` Trigger services, and the
``dte_batch`` topic. Every wait is a coroutine bounded by a wall-clock budget; the sweep's task
awaits them on the node's executor.
"""
from __future__ import annotations

import collections
import time

from rcl_interfaces.msg import ParameterType
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from ..common import interface as ifc
from ..common.cdr import split_dte_batch

#: How long the sim's graph entities may be missing before the sim counts as vanished.
VANISH_GRACE_S = 1.0


class SweepError(RuntimeError):
    """The sweep cannot go on; the text names the point and the cause."""


class SweepStopped(Exception):
    """~/stop was called."""


class Shutdown(Exception):
    """The context was shut down (a signal): end without any more ROS calls."""


class _Yield:
    """Give the executor one turn (it resumes the task at its next wake-up)."""

    def __await__(self):
        yield


class SimClient:
    """The sim node named ``name``, seen through its public interface from ``node``."""

    def __init__(self, node, name: str):
        self.node = node
        self.name = name
        ns = name.rsplit('/', 1)[0] or ''
        self.topic = f'{ns}/{ifc.DTE_BATCH}'
        self.inbox = collections.deque()
        self.receiving = False               # batches outside a sweep are not ours to keep
        # keep-all: a point's batches are never dropped on our side
        qos = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)
        self.sub = node.create_subscription(Float64MultiArray, self.topic, self._on_batch, qos,
                                            raw=True)
        self.srv = {k: node.create_client(Trigger, name + srv[1:])
                    for k, srv in (('pause', ifc.SRV_PAUSE), ('step', ifc.SRV_STEP),
                                   ('reset', ifc.SRV_RESET))}
        self.params = AsyncParameterClient(node, name)
        self.ready = False                   # seen once: from then on, its absence is noticed
        self._vanished_since = None
        self.stop_requested = lambda: False
        self.deadline = float('inf')
        self.budget = ('sim_timeout', 0.0)

    def destroy(self) -> None:
        self.node.destroy_subscription(self.sub)
        for c in self.srv.values():
            self.node.destroy_client(c)

    # ------------------------------------------------------------------ waiting
    def arm(self, name: str, seconds: float) -> None:
        """Start the wall-clock budget of what comes next (point_timeout or sim_timeout)."""
        self.budget = (name, seconds)
        self.deadline = time.monotonic() + seconds

    async def until(self, cond, what: str, point: str = '') -> None:
        while True:
            if not self.node.context.ok():
                raise Shutdown()
            # the budget first: a point that took too long failed, even if it is done now
            if time.monotonic() > self.deadline:
                present = self.ready and self.present()
                raise SweepError(f'{point}{what}: no answer within the {self.budget[0]} '
                                 f'of {self.budget[1]:g} s wall'
                                 + ('' if present or not self.ready else f'; {self.name} is gone'))
            if cond():
                return
            if self.stop_requested():
                raise SweepStopped()
            self._check_present(point)
            await _Yield()

    def present(self) -> bool:
        return self.srv['step'].service_is_ready() and self.sub.get_publisher_count() > 0

    def interface_ready(self) -> bool:
        return (self.params.services_are_ready()
                and all(c.service_is_ready() for c in self.srv.values())
                and self.sub.get_publisher_count() > 0)

    def _check_present(self, point: str) -> None:
        if not self.ready:
            return
        publishers = self.sub.get_publisher_count()
        if publishers > 1:
            raise SweepError(f'{point}{publishers} publishers on {self.topic}: two sim nodes '
                             f'share the name {self.name}?')
        if self.present():
            self._vanished_since = None
            return
        now = time.monotonic()
        if self._vanished_since is None:
            self._vanished_since = now
        elif now - self._vanished_since > VANISH_GRACE_S:
            raise SweepError(f'{point}the sim node {self.name} vanished (its ~/step service and '
                             'dte_batch publisher are gone)')

    # ------------------------------------------------------------------ calls
    def call_async(self, name: str):
        return self.srv[name].call_async(Trigger.Request())

    async def call(self, name: str, point: str = '') -> tuple[bool, dict]:
        """Call a sim control service; (success, the reply's fields)."""
        fut = self.call_async(name)
        await self.until(fut.done, f'{self.name}/{name}', point)
        r = fut.result()
        return r.success, ifc.read_sim_reply(r.message)

    def send_set(self, values: dict):
        """Send one atomic change (one revision of the sim); the future of its answer."""
        return self.params.set_parameters_atomically(
            [Parameter(k, value=v) for k, v in values.items()])

    async def await_set(self, fut, values: dict, point: str, what: str) -> None:
        await self.until(fut.done, 'set_parameters_atomically', point)
        result = fut.result().result
        if not result.successful:
            raise SweepError(f'{point}{self.name} refused {what} '
                             f'({", ".join(f"{k}={v!r}" for k, v in values.items())}): '
                             f'{result.reason}')

    async def get(self, names: list[str]) -> dict:
        fut = self.params.get_parameters(names)
        await self.until(fut.done, 'get_parameters')
        values = fut.result().values
        if len(values) != len(names):
            raise SweepError(f'{self.name} returned {len(values)} of {len(names)} '
                             'parameters: is it a gear_rig_sim sim_node?')
        out = {}
        for n, v in zip(names, values):
            if v.type == ParameterType.PARAMETER_NOT_SET:
                raise SweepError(f'{self.name} has no parameter {n!r}: is it a gear_rig_sim '
                                 'sim_node?')
            out[n] = parameter_value_to_python(v)
        return out

    # ------------------------------------------------------------------ batches
    def _on_batch(self, data) -> None:
        if not self.receiving:
            return
        try:
            self.inbox.append(split_dte_batch(data))
        except ValueError as exc:
            self.inbox.append(exc)

    def pop_batch(self, label: str):
        """Return the next (header, samples) of the inbox; an unreadable batch fails the point."""
        item = self.inbox.popleft()
        if isinstance(item, Exception):
            raise SweepError(f'{label}unreadable dte_batch: {item}')
        return item

    def check_inbox_empty(self, next_seq: int | None, label: str) -> None:
        while self.inbox:                   # anything here now was not asked for
            item = self.pop_batch(label)
            if next_seq is not None and int(item[0][ifc.H_SEQUENCE]) >= next_seq:
                raise SweepError(f'{label}the sim published tick {int(item[0][ifc.H_SEQUENCE])} '
                                 'that the sweep did not step (is it playing, or is another '
                                 'client stepping it?)')
