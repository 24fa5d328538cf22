"""Per-run DDS isolation: localhost-only discovery and a domain id no other live run holds."""

from __future__ import annotations

import os
import subprocess
import sys

from planning_common.isolation import DOMAIN_IDS, isolate_environment


def test_session_runs_localhost_only_with_a_domain_id():
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert int(os.environ["ROS_DOMAIN_ID"]) in DOMAIN_IDS


def test_live_runs_get_different_domain_ids():
    """Three concurrent processes each claim an id while the others still hold theirs."""
    script = ("import sys, time; from planning_common.isolation import isolate_environment; "
              "env = isolate_environment({}); print(env['ROS_DOMAIN_ID'], flush=True); sys.stdin.read()")
    children = [subprocess.Popen([sys.executable, "-c", script], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
                for _ in range(3)]
    try:
        ids = [int(child.stdout.readline()) for child in children]
    finally:
        for child in children:
            child.communicate("")
    assert len(set(ids)) == 3
    assert int(os.environ["ROS_DOMAIN_ID"]) not in ids  # this test session holds its own id


def test_a_given_domain_id_is_kept_and_static_peers_are_dropped():
    env = isolate_environment({"ROS_DOMAIN_ID": "42", "ROS_STATIC_PEERS": "192.0.2.1", "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"})
    assert env == {"ROS_DOMAIN_ID": "42", "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
                   "RMW_FASTRTPS_PUBLICATION_MODE": "SYNCHRONOUS"}
