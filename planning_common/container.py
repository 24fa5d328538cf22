"""Entry point of the stack's container images (docker/Dockerfile): ``run`` starts the image's process,
``health`` is its HEALTHCHECK.

    python -m planning_common.container run [ARGS...]     # the image's ENTRYPOINT; ARGS: the container's command
    python -m planning_common.container health            # exit 0 while the process has published lately

What to start comes from the image's ``image.json`` (written at build time by docker/build_venvs.py):
a node module, or a command (``hplan``, for the simulator and recorder images). A node is started
the way the simulator's launcher starts it (``planning_sim.stacks``): the interface table's
remappings and its node name, then what the environment says, then the image's own defaults (the
supervision image's prebuilt JIT cache), then ARGS -- later ``-p`` values win, so the container's
command overrides everything:

* ``HPLAN_MAP``: the map, a shipped name or a mounted ``.osm`` file (nodes that plan on a map);
* ``HPLAN_PARAMS_FILE`` / ``HPLAN_VEHICLE_FILE``: a mounted parameter or vehicle file; unset, the
  shipped defaults baked into the image apply;
* ``HPLAN_MODEL``: a mounted model folder or file (behaviour planner); unset, the shipped model;
* ``HPLAN_USE_SIM_TIME``: ``true`` against the simulator's ``/clock``;
* ``HPLAN_CAN_INTERFACE`` / ``HPLAN_CAN_CHANNEL``: the controller's vehicle bus (``socketcan`` and ``can0``
  on the car);
* ``HPLAN_LOCKSTEP`` / ``HPLAN_LOCKSTEP_AFTER``: bench only, ``true`` and the nodes (comma-separated)
  whose cycle at a time runs before this one's, to drive in lock-step with the simulator
  (``planning_common.ros.lockstep``).

A file named by one of these that does not exist stops the container at once with the variable and
the path (exit 2, like a node that cannot start), not with a default the user did not ask for.

**Liveness.** The process touches ``HPLAN_HEARTBEAT`` (a file on a tmpfs) whenever it publishes a
message, at most every 0.2 s; ``health`` is healthy while that file is younger than
``HPLAN_HEALTH_MAX_AGE`` seconds (default 2). A node that hangs, or spins without publishing, turns
unhealthy; a process that died has no health to report and Docker's restart policy takes over.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path
from typing import Callable, Sequence

IMAGE_FILE = Path(os.environ.get("HPLAN_IMAGE_FILE", "/opt/hplan/image.json"))
#: Exit status when the container's settings are unusable (as planning_common.ros.runner.STARTUP_FAILED).
SETTINGS_INVALID = 2
DEFAULT_HEALTH_MAX_AGE = 2.0  # s
HEARTBEAT_INTERVAL = 0.2  # s of wall time between touches of the heartbeat file

#: Environment variable -> (ROS parameter, whether it names a file that must exist, the nodes it applies
#: to: None for every node that plans on a map). One environment serves the whole stack; a node ignores
#: what is not its own.
PLANNING_NODES = ("behavior_planner", "trajectory_supervision", "safety_fallback", "trajectory_switch")
NODE_SETTINGS: dict[str, tuple[str, bool, tuple[str, ...] | None]] = {
    "HPLAN_MAP": ("map", False, PLANNING_NODES),  # a shipped name or a file: the node names a bad one itself
    "HPLAN_PARAMS_FILE": ("params_file", True, None),
    "HPLAN_VEHICLE_FILE": ("vehicle_file", True, None),
    "HPLAN_MODEL": ("model", True, ("behavior_planner",)),
    "HPLAN_USE_SIM_TIME": ("use_sim_time", False, None),
    "HPLAN_CAN_INTERFACE": ("can_interface", False, ("ackermann_controller",)),
    "HPLAN_CAN_CHANNEL": ("can_channel", False, ("ackermann_controller",)),
    "HPLAN_LOCKSTEP": ("lockstep", False, None),
}


class SettingsError(Exception):
    """The container's environment or image description is unusable; the message says why."""


def load_image(path: Path | None = None) -> dict:
    path = IMAGE_FILE if path is None else path
    try:
        image = json.loads(path.read_text())
    except (OSError, ValueError) as error:
        raise SettingsError(f"cannot read the image description {path}: {error}") from None
    if not (image.get("module") or image.get("command")):
        raise SettingsError(f"{path} names neither a node module nor a command")
    return image


def node_arguments(image: dict, environ: dict[str, str], extra: Sequence[str] = ()) -> list[str]:
    """The node's command line after its program name: ``--ros-args`` with the remappings, its name,
    the environment's settings and the image's defaults, then ``extra`` (the container's command)."""
    from planning_common.interfaces import NODE_PORTS, ros_remap_args

    node = image["node"]
    args = ros_remap_args(node) if node in NODE_PORTS else ["--ros-args"]
    args += ["-r", f"__node:={node}"]
    for variable, (parameter, is_file, nodes) in NODE_SETTINGS.items():
        value = environ.get(variable, "")
        if not value or (nodes is not None and node not in nodes):
            continue
        if is_file and not Path(value).exists():
            raise SettingsError(f"{variable}={value}: no such file or folder (is it mounted?)")
        args += ["-p", f"{parameter}:={value}"]
    after = [name.strip() for name in environ.get("HPLAN_LOCKSTEP_AFTER", "").split(",") if name.strip()]
    if after and environ.get("HPLAN_LOCKSTEP", "").lower() == "true":
        args += ["-p", "lockstep_after:=[" + ", ".join(f"'{name}'" for name in after) + "]"]
    args += list(image.get("default_arguments", ()))
    extra = list(extra)
    if extra and extra[0] == "--ros-args":
        extra = extra[1:]  # one --ros-args section
    return args + extra


def install_heartbeat(path: str | None, clock: Callable[[], float] = time.monotonic) -> None:
    """Touch ``path`` after every published message (at most every HEARTBEAT_INTERVAL)."""
    if not path:
        return
    from rclpy.publisher import Publisher

    heartbeat = Path(path)
    original = Publisher.publish
    last = [float("-inf")]
    failed = [False]

    def publish(self, msg) -> None:
        original(self, msg)
        now = clock()
        if now - last[0] < HEARTBEAT_INTERVAL:
            return
        last[0] = now
        try:
            heartbeat.touch()
        except OSError as error:  # liveness reporting must never take the node down
            if not failed[0]:
                failed[0] = True
                print(f"container: cannot write the heartbeat {heartbeat}: {error}; the health check will "
                      f"report unhealthy", file=sys.stderr)

    Publisher.publish = publish


def heartbeat_age(path: str, now: Callable[[], float] = time.time) -> float:
    """Seconds since the heartbeat file was touched (OSError when it was never written)."""
    return now() - os.stat(path).st_mtime


def run(argv: Sequence[str], environ: dict[str, str] | None = None) -> int:
    environ = dict(os.environ) if environ is None else environ
    try:
        image = load_image()
        if image.get("module"):
            arguments = node_arguments(image, environ, argv)
        else:
            arguments = list(argv)
    except SettingsError as error:
        print(f"container: cannot start: {error}", file=sys.stderr)
        return SETTINGS_INVALID
    install_heartbeat(environ.get("HPLAN_HEARTBEAT"))
    if image.get("module"):
        import importlib

        module = importlib.import_module(image["module"])
        return module.main([image["module"], *arguments])
    if image["command"] != "hplan":
        print(f"container: cannot start: unknown command {image['command']!r} in {IMAGE_FILE}", file=sys.stderr)
        return SETTINGS_INVALID
    from hplan_cli.main import main as hplan_main

    return hplan_main(arguments)


def health(environ: dict[str, str] | None = None) -> int:
    environ = dict(os.environ) if environ is None else environ
    path = environ.get("HPLAN_HEARTBEAT", "")
    try:
        max_age = float(environ.get("HPLAN_HEALTH_MAX_AGE", DEFAULT_HEALTH_MAX_AGE))
    except ValueError:
        print(f"HPLAN_HEALTH_MAX_AGE={environ['HPLAN_HEALTH_MAX_AGE']!r} is not a number")
        return 1
    if not path:
        print("HPLAN_HEARTBEAT is not set: no liveness to check")
        return 1
    try:
        age = heartbeat_age(path)
    except OSError:
        print(f"no heartbeat yet ({path}): nothing published")
        return 1
    if age > max_age:
        print(f"last published {age:.1f} s ago (more than {max_age:g} s)")
        return 1
    print(f"published {age:.1f} s ago")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] not in ("run", "health"):
        print("usage: python -m planning_common.container run [ARGS...] | health", file=sys.stderr)
        return SETTINGS_INVALID
    if argv[0] == "health":
        return health()
    return run(argv[1:])


if __name__ == "__main__":
    sys.exit(main())
