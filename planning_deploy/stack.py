"""The stack in containers through docker/compose.yaml: one compose project per run, stopped and removed by
its own name (``hplan images test`` and tests/containers)."""

from __future__ import annotations

import json
import subprocess
import time
from pathlib import Path
from typing import Sequence

from planning_deploy.images import COMPOSE_FILE, ImageError, run

#: The stack's node services, in the compose file.
NODE_SERVICES = ("behavior-planner", "trajectory-supervision", "safety-fallback", "trajectory-switch",
                 "ackermann-controller")
RECORDINGS = "/var/lib/hplan/recordings"


class ComposeProject:
    """``docker-compose -p NAME -f docker/compose.yaml --profile bench ...`` with the run's environment."""

    def __init__(self, name: str, env: dict[str, str], compose_file: Path = COMPOSE_FILE) -> None:
        self.name = name
        self.env = env
        self.compose_file = compose_file

    def __call__(self, *args: str, check: bool = True, capture: bool = True) -> subprocess.CompletedProcess:
        return run(["docker-compose", "-p", self.name, "-f", self.compose_file, "--profile", "bench", *args],
                   env=self.env, capture=capture, check=check)

    def docker(self, *args: str, check: bool = True) -> subprocess.CompletedProcess:
        return run(["docker", *args], env=self.env, capture=True, check=check)

    def container(self, service: str) -> str:
        """The id of the service's container (ImageError when it has none)."""
        ids = self("ps", "-a", "-q", service).stdout.split()
        if not ids:
            raise ImageError(f"compose project {self.name} has no container for {service}")
        return ids[0]

    def state(self, service: str) -> dict:
        return json.loads(self.docker("inspect", "--format", "{{json .State}}", self.container(service)).stdout)

    def exec(self, service: str, *command: str, check: bool = False) -> subprocess.CompletedProcess:
        return self.docker("exec", self.container(service), *command, check=check)

    def publishing(self, service: str) -> bool:
        """The service's own health check passes now (it published within its limit)."""
        return self.exec(service, "/opt/hplan/venv/bin/python", "-m", "planning_common.container",
                         "health").returncode == 0

    def wait_until(self, condition, timeout: float, what: str, poll: float = 0.5) -> float:
        """Poll ``condition`` until it holds; the seconds it took (ImageError naming ``what`` on timeout)."""
        started = time.monotonic()
        while not condition():
            if time.monotonic() - started > timeout:
                raise ImageError(f"{what}: not within {timeout:.0f} s (compose project {self.name})")
            time.sleep(poll)
        return time.monotonic() - started

    def wait_exit(self, service: str, timeout: float) -> int:
        """Wait for the service's container to exit; its exit code."""
        self.wait_until(lambda: not self.state(service)["Running"], timeout, f"{service} to finish")
        return int(self.state(service)["ExitCode"])

    def copy_out(self, service: str, source: str, dest: Path) -> Path:
        dest.parent.mkdir(parents=True, exist_ok=True)
        self.docker("cp", f"{self.container(service)}:{source}", str(dest))
        return dest

    def logs(self, services: Sequence[str] = (), tail: int = 40) -> str:
        return self("logs", "--no-color", "--tail", str(tail), *services, check=False).stdout

    def down(self) -> None:
        """Stop and remove the project's containers, networks and volumes (by its name)."""
        self("down", "--volumes", "--remove-orphans", "--timeout", "10", check=False)
