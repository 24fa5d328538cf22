"""Keep every ROS run on this machine and away from other runs.

Fast DDS with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` sends no packet
off the host. A per-run ``ROS_DOMAIN_ID`` keeps concurrent runs (two test
suites, a demo beside a test) from hearing each other: a run claims a free id
by holding an exclusive lock file for as long as it lives, so two live runs
never share one. Children inherit the environment, and with it the id.
"""

from __future__ import annotations

import fcntl
import os
import tempfile
from pathlib import Path
from typing import IO

#: Fast DDS derives UDP ports from the domain id (7400 + 250 * id + ...). Ids up to
#: 101 keep them below Linux's ephemeral port range; 0 is everyone's default.
DOMAIN_IDS = range(1, 102)
LOCK_DIR = Path(tempfile.gettempdir()) / "hplan-ros-domains"

_held: list[IO] = []


def claim_domain_id() -> int:
    """Lock and return a domain id no other live run holds; the lock lasts for this process."""
    LOCK_DIR.mkdir(parents=True, exist_ok=True)
    start = os.getpid() % len(DOMAIN_IDS)  # spread concurrent claimants over the range
    for offset in range(len(DOMAIN_IDS)):
        domain_id = DOMAIN_IDS[(start + offset) % len(DOMAIN_IDS)]
        handle = open(LOCK_DIR / f"{domain_id}.lock", "a")  # noqa: SIM115 -- held open on purpose
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            continue
        _held.append(handle)
        return domain_id
    raise RuntimeError(f"every ROS domain id in {DOMAIN_IDS.start}..{DOMAIN_IDS.stop - 1} is held by a live run")


def isolate_environment(environ: dict | None = None) -> dict:
    """Set localhost-only discovery and, unless one is given, a claimed domain id, in ``environ``."""
    environ = os.environ if environ is None else environ
    environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    environ.pop("ROS_STATIC_PEERS", None)  # static peers could name other hosts
    environ.pop("ROS_LOCALHOST_ONLY", None)  # deprecated in Jazzy; the range above replaces it
    # Writes leave in the publishing thread, in order; the lock-step simulator relies on it
    # (data stamped t reaches a node before /clock = t). Jazzy's default, pinned here.
    environ["RMW_FASTRTPS_PUBLICATION_MODE"] = "SYNCHRONOUS"
    if not environ.get("ROS_DOMAIN_ID"):
        environ["ROS_DOMAIN_ID"] = str(claim_domain_id())
    return environ
