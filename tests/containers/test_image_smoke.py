"""The two lightest images alone (what CI builds): they start as the unprivileged user on a read-only
root, report healthy from their own liveness, and hear each other over DDS across containers."""

from __future__ import annotations

import threading
import time

import pytest

pytestmark = [pytest.mark.containers, pytest.mark.timeout(900)]

IMAGES = ("safety-fallback", "ackermann-controller")
#: Run inside the controller's container: does it hear the fallback's diagnostics from the other one?
HEARS_THE_FALLBACK = """
import sys, time, rclpy
from diagnostic_msgs.msg import DiagnosticArray
rclpy.init()
node = rclpy.create_node("smoke_listener")
heard = []
node.create_subscription(DiagnosticArray, "/diagnostics",
                         lambda m: heard.extend(s.hardware_id for s in m.status), 10)
end = time.monotonic() + 20
while "safety_fallback_node" not in heard and time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.1)
print("heard", sorted(set(heard)))
sys.exit(0 if "safety_fallback_node" in heard else 1)
"""


#: Run inside the controller's container for ``sys.argv[1]`` s: the wall-clock times at which it heard
#: the fallback's diagnostics, one per line (the kernel's clock, so the host compares them).
LISTENS_TO_THE_FALLBACK = """
import sys, time, rclpy
from diagnostic_msgs.msg import DiagnosticArray
rclpy.init()
node = rclpy.create_node("restart_listener")
def heard(msg):
    if any(s.hardware_id == "safety_fallback_node" for s in msg.status):
        print(f"{time.time():.3f}", flush=True)
node.create_subscription(DiagnosticArray, "/diagnostics", heard, 10)
end = time.monotonic() + float(sys.argv[1])
while time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.1)
"""


@pytest.fixture(scope="module")
def pair(compose_project):
    # Wall-clock time: without a simulator both nodes cycle on their own timers, with no inputs.
    compose = compose_project(IMAGES, HPLAN_USE_SIM_TIME="false", HPLAN_MAP="test_track")
    compose("up", "-d", "ipc", *IMAGES)
    for service in IMAGES:
        compose.wait_until(lambda service=service: compose.publishing(service), 60, f"{service} to publish")
    return compose


def test_the_images_run_unprivileged_on_a_read_only_root(pair):
    for service in IMAGES:
        assert pair.exec(service, "id", "-u").stdout.strip() == "10001", service
        refused = pair.exec(service, "sh", "-c", "touch /probe-root-write")
        assert refused.returncode != 0 and "Read-only file system" in refused.stderr, service


def test_they_hear_each_other_over_dds_across_containers(pair):
    heard = pair.exec("ackermann-controller", "/opt/hplan/venv/bin/python", "-c", HEARS_THE_FALLBACK)
    assert heard.returncode == 0, (heard.stdout, heard.stderr, pair.logs())


def test_a_missing_mounted_file_stops_the_container_with_the_variable_and_path(pair):
    result = pair.docker("run", "--rm", "--network", "host", "-e", "HPLAN_PARAMS_FILE=/etc/hplan/absent.yaml",
                         "hplan/safety-fallback:latest", check=False)
    assert result.returncode == 2
    assert "HPLAN_PARAMS_FILE=/etc/hplan/absent.yaml: no such file" in result.stderr


def test_a_node_killed_and_started_again_is_heard_again_by_a_node_that_kept_running(pair):
    """A crashed node's container restarts (``restart: unless-stopped``) within seconds, long before
    DDS gives up on the dead participant (its lease): the nodes that kept running must hear the new one."""
    listening = 45.0
    result: dict = {}
    listener = threading.Thread(target=lambda: result.update(done=pair.exec(
        "ackermann-controller", "/opt/hplan/venv/bin/python", "-c", LISTENS_TO_THE_FALLBACK, str(listening))))
    listener.start()
    time.sleep(8.0)
    pair.docker("kill", pair.container("safety-fallback"))
    killed = time.time()
    time.sleep(3.0)
    pair.docker("start", pair.container("safety-fallback"))
    pair.wait_until(lambda: pair.publishing("safety-fallback"), 60, "the fallback to publish again")
    publishing_again = time.time()
    listener.join(listening + 30.0)
    times = [float(line) for line in result["done"].stdout.split()]
    before = [t for t in times if t < killed]
    after = [t for t in times if t > publishing_again]
    assert before, ("the listener never heard the fallback before the kill", result["done"].stderr, pair.logs())
    assert after, (f"heard {len(before)} diagnostics before the kill and none in the "
                   f"{listening - (publishing_again - killed) - 8.0:.0f} s after the restarted fallback "
                   f"published again", result["done"].stderr, pair.logs())
    print(f"\nfallback killed, started 3 s later, publishing {publishing_again - killed:.1f} s after the kill; "
          f"heard again {after[0] - publishing_again:.1f} s after that ({len(after)} diagnostics)")
