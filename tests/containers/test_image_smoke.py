"""The two lightest images alone (what CI builds): they start as the unprivileged user on a read-only
root, report healthy from their own liveness, and hear each other over DDS across containers."""

from __future__ import annotations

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
