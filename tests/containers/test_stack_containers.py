"""The stack in Docker containers against the simulator, as on the vehicle PC (docker/compose.yaml).

Run by ``make images-test`` (``hplan images test``), which builds the images offline first and passes
``DOCKER_HOST``; anywhere else these tests are skipped, with the reason. Two real-time drives of the
test-track demo scenario, each recorded by the recorder container (every interface topic, and the CAN
frames on the udp_multicast bus):

1. the whole drive in lock-step (each step waits for the nodes' answers, over DDS between the
   containers): the drive every other engine gives, to the scenario's success criteria;
2. a drive in real time, as on the car, with faults: the supervision container is killed mid-drive and
   started again, then the switch container; each is checked from the recording.

Every container of the run belongs to one compose project named after this process; the module's
fixture removes it (containers and volumes) whatever happens.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from pathlib import Path

import pytest

from planning_common.interfaces import T
from planning_common.recording import BagReader, deserialize
from planning_common.vehicle_interface import COMMAND_IDS, STATUS_IDS
from planning_deploy.stack import NODE_SERVICES, RECORDINGS, ComposeProject

pytestmark = [pytest.mark.containers, pytest.mark.timeout(1800)]

NS = 1_000_000_000
SOURCE_SUPERVISED, SOURCE_FALLBACK = 2, 3
IMAGE_UID = "10001"
#: The demo scenario lasts 120 s of simulated time at most; in lock-step over DDS with five nodes the
#: simulation runs at about 0.3x real time here.
DRIVE_TIMEOUT_S = 900.0
LOCKSTEP = {"HPLAN_LOCKSTEP": "true", "HPLAN_SIM_LOCKSTEP": "lockstep", "HPLAN_SIM_REALTIME": "0"}
REAL_TIME = {"HPLAN_LOCKSTEP": "false", "HPLAN_SIM_LOCKSTEP": "no-lockstep", "HPLAN_SIM_REALTIME": "1"}


@pytest.fixture(scope="module")
def project(compose_project):
    """The whole stack, the simulator and the recorder, against simulated time."""
    return compose_project((*NODE_SERVICES, "simulator", "recorder"), HPLAN_USE_SIM_TIME="true", HPLAN_MAP="test_track")


def _start_drive(compose: ComposeProject, recording: str, timing: dict[str, str], tmp_path_factory) -> Path:
    """Fresh node containers (a new drive starts at t = 0: the nodes must not keep the last drive's
    clock), a recorder writing to ``recording``, the simulator; returns once the drive runs, with a
    folder for what it leaves."""
    compose.env.update(timing, HPLAN_RECORDING=recording)
    compose("up", "-d", "--force-recreate", "ipc", *NODE_SERVICES, "recorder")
    compose.wait_until(lambda: all(compose.state(s)["Running"] for s in (*NODE_SERVICES, "recorder")), 60,
                       "the node and recorder containers to run")
    compose("up", "-d", "--no-deps", "--force-recreate", "simulator")
    # The switch publishes once /clock runs, i.e. once the simulator found every node up and subscribed.
    compose.wait_until(lambda: compose.publishing("trajectory-switch"), 180, "the drive to start")
    return tmp_path_factory.mktemp(recording)


def _finish(compose: ComposeProject, recording: str, out: Path) -> Path:
    compose("stop", "-t", "30", "recorder")
    return compose.copy_out("recorder", f"{RECORDINGS}/{recording}", out / recording)


def _read(bag: Path, topics: list[str]) -> dict[str, list[tuple[float, object]]]:
    """(simulated time s, message) per topic."""
    found: dict[str, list] = {topic: [] for topic in topics}
    with BagReader(bag) as reader:
        for message in reader.messages(topics=topics):
            found[message.topic].append((message.log_time_ns / NS, deserialize(message)))
    return found


@pytest.fixture(scope="module")
def demo_drive(project, tmp_path_factory):
    """The demo scenario, driven to its end; what the containers showed from inside, mid-drive."""
    out = _start_drive(project, "demo", LOCKSTEP, tmp_path_factory)
    inside = {}
    for service in (*NODE_SERVICES, "simulator", "recorder"):
        uid = project.exec(service, "id", "-u").stdout.strip()
        writes_root = project.exec(service, "sh", "-c", "touch /probe-root-write").returncode == 0
        inside[service] = {"uid": uid, "root_writable": writes_root}
    time.sleep(12)  # health checks run every 5 s: give each a few
    health = {s: (project.state(s).get("Health") or {}).get("Status") for s in NODE_SERVICES}
    exit_code = project.wait_exit("simulator", DRIVE_TIMEOUT_S)
    bag = _finish(project, "demo", out)
    summary_file = project.copy_out("simulator", f"{RECORDINGS}/demo-summary.json", out / "summary.json")
    import json

    return {"bag": bag, "summary": json.loads(summary_file.read_text()), "exit_code": exit_code,
            "inside": inside, "health": health, "logs": project.logs()}


def test_the_demo_drive_meets_its_success_criteria(demo_drive):
    summary = demo_drive["summary"]
    assert demo_drive["exit_code"] == 0, demo_drive["logs"]
    assert summary["success"], (summary["failures"], demo_drive["logs"])
    assert summary["metrics"]["collisions"] == 0
    assert summary["can"]["accepted_frames"] > 1000 and not any(summary["can"]["rejected_frames"].values())
    print(f"\ndemo drive in containers: {summary['sim_time']:.1f} s simulated in {summary['wall_time_s']:.1f} s, "
          f"switch decisions {summary['switch_decisions']}, fallback share {summary['fallback_share']:.2f}")


def test_messages_crossed_the_container_boundaries_over_dds(demo_drive):
    """The recorder, a container of its own, heard every node's output and the simulator's."""
    topics = [T.EGO_STATE.value, T.REFERENCE.value, T.SUPERVISED.value, T.SUPERVISION_STATUS.value,
              T.FALLBACK.value, T.SELECTED.value, T.SWITCH_DECISION.value, T.DIAGNOSTICS.value]
    found = _read(demo_drive["bag"], topics)
    duration = demo_drive["summary"]["sim_time"]
    for topic in topics[:-1]:
        assert len(found[topic]) > 2 * duration, f"{topic}: {len(found[topic])} messages in {duration:.0f} s"
    reporters = Counter(status.hardware_id for _, array in found[T.DIAGNOSTICS.value] for status in array.status)
    for hardware_id in ("behavior_planner_node", "trajectory_supervision_node", "safety_fallback_node",
                        "trajectory_switch_node", "ackermann_controller", "planning_sim"):
        assert reporters[hardware_id] > duration, reporters
    latencies = sorted(float(value.value) for _, array in found[T.DIAGNOSTICS.value] for status in array.status
                       if status.hardware_id == "behavior_planner_node" for value in status.values
                       if value.key == "inference_time_ms")
    assert latencies and all(math.isfinite(x) for x in latencies)
    p50, p99 = latencies[len(latencies) // 2], latencies[min(len(latencies) - 1, int(0.99 * len(latencies)))]
    print(f"\nbehaviour planner in its ONNX Runtime image: inference p50 {p50:.1f} ms, p99 {p99:.1f} ms "
          f"over {len(latencies)} cycles")


def test_can_frames_crossed_between_the_controller_and_simulator_containers(demo_drive):
    import can

    frames = Counter(m.arbitration_id for m in can.LogReader(str(demo_drive["bag"] / "can.log")))
    duration = demo_drive["summary"]["sim_time"]
    commands = sum(frames[i] for i in COMMAND_IDS)
    statuses = sum(frames[i] for i in STATUS_IDS)
    assert commands > 10 * duration, frames  # the controller's frames, over udp_multicast (hop limit 0)
    assert statuses > 10 * duration, frames  # the simulated vehicle's
    print(f"\nCAN frames logged by the recorder container: {commands} commands, {statuses} vehicle status")


def test_every_container_runs_as_non_root_on_a_read_only_root(demo_drive):
    for service, seen in demo_drive["inside"].items():
        assert seen["uid"] == IMAGE_UID, (service, seen)
        assert not seen["root_writable"], service


def test_the_nodes_report_healthy_from_their_own_liveness(demo_drive):
    assert demo_drive["health"] == dict.fromkeys(NODE_SERVICES, "healthy"), demo_drive["health"]


# -- faults ------------------------------------------------------------------------------------


def _gap(times: list[float], longer_than: float) -> tuple[float, float]:
    """The first pause between consecutive messages longer than ``longer_than`` s: (last before, first after)."""
    for before, after in zip(times, times[1:]):
        if after - before > longer_than:
            return before, after
    raise AssertionError(f"no pause longer than {longer_than} s among {len(times)} messages")


@pytest.fixture(scope="module")
def fault_drive(project, tmp_path_factory):
    """Kill the supervision mid-drive, start it again; then the same with the switch."""
    out = _start_drive(project, "faults", REAL_TIME, tmp_path_factory)
    time.sleep(10.0)
    project.docker("kill", project.container("trajectory-supervision"))
    time.sleep(8.0)
    project.docker("start", project.container("trajectory-supervision"))
    # From `docker start` to its first published message: the container, the node, the JIT cache loaded.
    back_after = project.wait_until(lambda: project.publishing("trajectory-supervision"), 60,
                                    "the supervision to come back", poll=0.1)
    time.sleep(12.0)
    project.docker("kill", project.container("trajectory-switch"))
    time.sleep(10.0)
    project.docker("start", project.container("trajectory-switch"))
    project.wait_until(lambda: project.publishing("trajectory-switch"), 60, "the switch to come back")
    time.sleep(12.0)
    project("stop", "-t", "10", "simulator")
    return {"bag": _finish(project, "faults", out), "logs": project.logs(), "supervision_back_after_s": back_after}


def test_killing_the_supervision_selects_the_fallback_and_its_restart_recovers(fault_drive):
    found = _read(fault_drive["bag"], [T.SUPERVISION_STATUS.value, T.SWITCH_DECISION.value])
    last_status, first_status = _gap([t for t, _ in found[T.SUPERVISION_STATUS.value]], 3.0)
    decisions = found[T.SWITCH_DECISION.value]
    # The switch's own staleness limits take it off the supervised plan within a few cycles. (A cycle in
    # which the fallback's plan fails the validator too publishes nothing, SOURCE_UNKNOWN: the
    # controller bridges on the last plan, the known weakness where a straight meets an arc.)
    during = Counter(d.selected_source for t, d in decisions if last_status + 1.0 < t < first_status)
    assert during and SOURCE_SUPERVISED not in during, during
    assert during[SOURCE_FALLBACK] >= 0.9 * sum(during.values()), during
    after = [d.selected_source for t, d in decisions if t > first_status]
    assert SOURCE_SUPERVISED in after, (Counter(after), fault_drive["logs"])
    print(f"\nsupervision down {first_status - last_status:.1f} s: decisions {dict(during)}; publishing "
          f"again {fault_drive['supervision_back_after_s']:.1f} s after docker start; after its restart {Counter(after)}")


def test_killing_the_switch_brakes_to_standstill_and_its_restart_recovers(fault_drive):
    found = _read(fault_drive["bag"], [T.SWITCH_DECISION.value, T.EGO_STATE.value])
    decided, recorded = found[T.SWITCH_DECISION.value][-1][0], found[T.EGO_STATE.value][-1][0]
    # Seen once in two runs (cause not found): the restarted switch's container reported healthy (it
    # published), yet the recorder heard nothing from it -- no decision, no diagnostics -- to the end.
    assert recorded - decided < 3.0, (f"the switch's decisions end {recorded - decided:.1f} s before the "
                                      f"recording does: the restarted switch was never heard", fault_drive["logs"])
    last_decision, first_decision = _gap([t for t, _ in found[T.SWITCH_DECISION.value]], 3.0)
    speeds = [(t, ego.velocity) for t, ego in found[T.EGO_STATE.value]]
    before = [v for t, v in speeds if last_decision - 0.5 < t <= last_decision]
    while_dead = [v for t, v in speeds if last_decision < t < first_decision]
    assert before and max(before) > 1.0, "the vehicle was moving when the switch died"
    assert while_dead[-1] < 0.05, f"no standstill without the switch: {while_dead[-1]:.2f} m/s"
    after = [d.selected_source for t, d in found[T.SWITCH_DECISION.value] if t > first_decision]
    assert SOURCE_SUPERVISED in after, (Counter(after), fault_drive["logs"])
    print(f"\nswitch down {first_decision - last_decision:.1f} s: {max(before):.1f} m/s -> {while_dead[-1]:.2f} m/s; "
          f"after its restart {Counter(after)}")
