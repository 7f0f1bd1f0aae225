"""
What an operator does from the command line, as a client node: wait on the ROS graph, call.

Used by ``demo`` (the offline tools may not import rclpy themselves): it waits until the
recorder has subscribed to every topic, as ``ros2 topic info -v`` would show, then calls the
sweep's ``~/start`` as ``ros2 service call`` would.
"""
from __future__ import annotations

import time


def start_sweep_once_recorded(domain: int, topics, recorder: str = 'recorder_node',
                              sweep: str = '/sweep_node', timeout: float = 30.0) -> str:
    """
    Wait until the recorder subscribes to every topic, then call the sweep's ~/start.

    As `ros2 topic info -v` and `ros2 service call` would. Returns '' or what went wrong.
    """
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from std_srvs.srv import Trigger
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=domain)
    try:
        node = rclpy.create_node('demo_operator', context=ctx)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        end = time.monotonic() + timeout

        def missing():
            return [t for t in topics if not any(
                i.node_name == recorder for i in node.get_subscriptions_info_by_topic(t))]
        while missing() and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        if missing():
            return f'{recorder} never subscribed to {", ".join(missing())}'
        cli = node.create_client(Trigger, f'{sweep}/start')
        while not cli.service_is_ready() and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        if not cli.service_is_ready():
            return f'{sweep}/start never appeared'
        fut = cli.call_async(Trigger.Request())
        while not fut.done() and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        if not fut.done():
            return f'{sweep}/start did not answer'
        r = fut.result()
        return '' if r.success else r.message
    finally:
        ctx.try_shutdown()
