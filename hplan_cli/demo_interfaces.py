"""``hplan demo`` (foundation stage): every planning_msgs type across two processes.

Starts ``planning_common.ros.echo_peer`` as a child process, publishes one
fully populated message of each planning_msgs type -- plus one with NaN,
infinities and extreme values -- and checks that the bytes echoed back equal
the bytes sent. Prints a table of what it did.
"""

from __future__ import annotations

import subprocess
import sys
import time
from typing import Callable

from planning_common.isolation import isolate_environment


def run_interfaces_demo(*, timeout: float, echo: Callable[[str], None]) -> bool:
    env = isolate_environment()
    import rclpy
    from rclpy.serialization import deserialize_message, serialize_message

    from planning_common.ros.echo_peer import ECHO_PREFIX, ECHO_QOS, echo_matched
    from planning_common.ros.samples import planning_message_classes, populated, same_message

    classes = planning_message_classes()
    topics = {name: f"/hplan/demo/{name}" for name in classes}
    peer = subprocess.Popen([sys.executable, "-m", "planning_common.ros.echo_peer",
                             *(f"{topics[n]}=planning_msgs/msg/{n}" for n in classes)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node("hplan_demo", context=context)
        executor = rclpy.executors.SingleThreadedExecutor(context=context)
        executor.add_node(node)
        received: dict[str, list[bytes]] = {name: [] for name in classes}
        publishers, subscriptions = {}, {}
        for name, cls in classes.items():
            publishers[name] = node.create_publisher(cls, topics[name], ECHO_QOS)
            subscriptions[name] = node.create_subscription(cls, ECHO_PREFIX + topics[name], received[name].append,
                                                           ECHO_QOS, raw=True)
        echo(f"demo: ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']}, localhost-only discovery; "
             f"echo peer is process {peer.pid}")
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and not echo_matched(publishers.values(), subscriptions.values()):
            executor.spin_once(timeout_sec=0.05)
        sent = {name: [populated(cls), populated(cls, extreme=True)] for name, cls in classes.items()}
        started = time.monotonic()
        for name, payloads in sent.items():
            for payload in payloads:
                publishers[name].publish(serialize_message(payload))
        while time.monotonic() < deadline and any(len(received[n]) < 2 for n in classes):
            executor.spin_once(timeout_sec=0.05)
        elapsed = time.monotonic() - started
        echo(f"{'type':22} {'bytes sent':>10} {'echoed':>7}  result")
        ok = True
        for name, cls in classes.items():
            echoed = [deserialize_message(raw, cls) for raw in received[name]]
            intact = len(echoed) == len(sent[name]) and all(map(same_message, echoed, sent[name]))
            ok &= intact
            sizes = "+".join(str(len(serialize_message(p))) for p in sent[name])
            echo(f"{name:22} {sizes:>10} {len(received[name]):>7}  {'intact' if intact else 'MISMATCH'}")
        echo(f"demo: {sum(len(v) for v in received.values())} of {2 * len(classes)} messages came back "
             f"through a second process in {elapsed * 1000:.0f} ms; NaN and extreme values carried unchanged"
             if ok else "demo: FAILED")
        return ok
    finally:
        rclpy.try_shutdown(context=context)
        peer.terminate()
        try:
            peer.wait(timeout=10)
        except subprocess.TimeoutExpired:
            peer.kill()
