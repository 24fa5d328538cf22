"""Building the stack's container images offline, and a Docker daemon of the project's own to build
and run them on (``hplan images``, ``make images-test``).

The offline path, as a vehicle team behind a firewall uses it:

1. :func:`gather_wheelhouse` downloads every wheel the images need into ``build/wheelhouse`` on the host
   (``pip download``, pinned by requirements.lock); the image build installs only from there
   (``pip install --no-index``), so nothing inside a build reaches a registry;
2. :func:`make_base_images` makes the base images with ``debootstrap`` and ``docker import``: Debian
   bookworm with python3 (runtime), and the same with the compilers planning_msgs needs (build);
3. :func:`build_images` builds docker/Dockerfile on them once per image (``--build-arg IMAGE=<name>``).

:class:`DockerDaemon` is the daemon: the one ``DOCKER_HOST`` names when it answers, else ``dockerd``
started here with the vfs storage driver, its data under ``build/docker`` (git-ignored), on a socket
of its own, and stopped again by its own pid. Everything it builds and runs carries this project's
names (``hplan/<image>``, a compose project of the caller's), and is removed by those names.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import yaml

ROOT = Path(__file__).resolve().parents[1]
DOCKER_DIR = ROOT / "docker"
SPEC_FILE = DOCKER_DIR / "images.yaml"
DOCKERFILE = DOCKER_DIR / "Dockerfile"
COMPOSE_FILE = DOCKER_DIR / "compose.yaml"
WHEELHOUSE = ROOT / "build" / "wheelhouse"
STATE_DIR = ROOT / "build" / "docker"
PIP_VERSION = "26.3"  # as tools/setup_env.py and docker/build_venvs.py
BASE_IMAGE = "hplan/base:bookworm"
BUILD_BASE_IMAGE = "hplan/base-build:bookworm"
DEBIAN_SUITE = "bookworm"
DEBIAN_MIRROR = "http://deb.debian.org/debian"
#: Debian packages of the base images (debootstrap --variant=minbase adds them to the essentials).
RUNTIME_PACKAGES = ("python3", "python3-venv", "ca-certificates")
BUILD_PACKAGES = ("build-essential", "python3-dev")
#: Host tools and the Debian packages that carry them.
HOST_TOOLS = {"dockerd": "docker.io", "docker": "docker.io", "docker-compose": "docker-compose",
              "debootstrap": "debootstrap"}


class ImageError(RuntimeError):
    """A step of the image build or bring-up failed; the message says which and why."""


@dataclass(frozen=True)
class ImageSpec:
    """One image of docker/images.yaml."""

    name: str
    packages: tuple[str, ...]
    requirements: tuple[str, ...]
    node: str | None = None  # the ROS node it runs, or None for a command image
    module: str | None = None
    command: str | None = None
    models: bool = False

    @property
    def tag(self) -> str:
        return f"hplan/{self.name}"


@dataclass(frozen=True)
class ImagesSpec:
    common_requirements: tuple[str, ...]
    build_requirements: tuple[str, ...]
    images: dict[str, ImageSpec]

    def wheelhouse_requirements(self) -> list[str]:
        """Every requirement of every stage, once (pip resolves their dependencies)."""
        names = dict.fromkeys((f"pip=={PIP_VERSION}", "setuptools", "wheel", *self.common_requirements,
                               *self.build_requirements))
        for image in self.images.values():
            names.update(dict.fromkeys(image.requirements))
        return list(names)


def load_spec(path: Path = SPEC_FILE) -> ImagesSpec:
    raw = yaml.safe_load(path.read_text())
    images = {}
    for name, entry in raw["images"].items():
        if bool(entry.get("module")) == bool(entry.get("command")):
            raise ImageError(f"{path}: image {name} needs exactly one of module (a node) and command")
        images[name] = ImageSpec(name=name, packages=tuple(entry["packages"]),
                                 requirements=tuple(entry.get("requirements", ())), node=entry.get("node"),
                                 module=entry.get("module"), command=entry.get("command"),
                                 models=bool(entry.get("models", False)))
    return ImagesSpec(tuple(raw["common_requirements"]), tuple(raw["build_requirements"]), images)


def run(cmd: Sequence[str | Path], *, env: dict | None = None, capture: bool = False,
        log: Path | None = None, check: bool = True) -> subprocess.CompletedProcess:
    """Run a command; ImageError with its tail when it fails (``log``: its output goes there)."""
    args = [str(c) for c in cmd]
    if shutil.which(args[0], path=(env if env is not None else os.environ).get("PATH")) is None:
        package = HOST_TOOLS.get(args[0])
        hint = f": apt-get install {package}" if package else ""
        raise ImageError(f"{args[0]} is not installed here{hint}")
    if log is not None:
        log.parent.mkdir(parents=True, exist_ok=True)
        with open(log, "w") as out:
            proc = subprocess.run(args, env=env, stdout=out, stderr=subprocess.STDOUT, text=True)
        if check and proc.returncode != 0:
            tail = "".join(log.read_text().splitlines(keepends=True)[-30:])
            raise ImageError(f"{' '.join(args[:4])} ... failed (exit {proc.returncode}); log {log}:\n{tail}")
        return proc
    proc = subprocess.run(args, env=env, capture_output=capture, text=True)
    if check and proc.returncode != 0:
        detail = f":\n{(proc.stderr or '')[-3000:]}" if capture else ""
        raise ImageError(f"{' '.join(args)} failed (exit {proc.returncode}){detail}")
    return proc


# ---------------------------------------------------------------- host tools


def ensure_host_tools(tools: Sequence[str] = tuple(HOST_TOOLS)) -> None:
    """Install Debian's docker.io, docker-compose and debootstrap where missing (needs root)."""
    missing = sorted({HOST_TOOLS[tool] for tool in tools if shutil.which(tool) is None})
    if not missing:
        return
    if os.geteuid() != 0:
        raise ImageError(f"missing {', '.join(missing)}: install them (apt-get install {' '.join(missing)}) or run "
                         f"as root")
    print(f"[images] installing {', '.join(missing)} from Debian", flush=True)
    env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
    install = ["apt-get", "install", "-y", "--no-install-recommends", *missing]
    if run(install, env=env, log=STATE_DIR / "logs" / "apt-get.log", check=False).returncode != 0:
        # A fresh machine may have no package lists yet.
        run(["apt-get", "update"], env=env, log=STATE_DIR / "logs" / "apt-get-update.log")
        run(install, env=env, log=STATE_DIR / "logs" / "apt-get.log")


# ---------------------------------------------------------------- the daemon


class DockerDaemon:
    """A Docker daemon to build and run on: the caller's (``DOCKER_HOST``) when it answers, else one
    started here (vfs storage, data under ``state_dir``); :meth:`stop` stops only one started here."""

    def __init__(self, state_dir: Path = STATE_DIR) -> None:
        self.state_dir = state_dir
        # The socket and the daemon's run-time state live under a short path of their own: unix socket
        # paths are limited to 107 bytes, and containerd's sockets sit deep inside the exec root.
        digest = hashlib.sha256(str(state_dir.resolve()).encode()).hexdigest()[:10]
        self.runtime_dir = Path(tempfile.gettempdir()) / f"hplan-docker-{digest}"
        self.socket = self.runtime_dir / "docker.sock"
        self.pidfile = self.runtime_dir / "dockerd.pid"
        self.started_here = False
        self.host = os.environ.get("DOCKER_HOST", "")

    @property
    def env(self) -> dict[str, str]:
        return dict(os.environ, DOCKER_HOST=self.host)

    def answers(self) -> bool:
        if not self.host:
            return False
        return run(["docker", "info", "--format", "{{.ServerVersion}}"], env=self.env, capture=True,
                   check=False).returncode == 0

    def start(self, timeout: float = 60.0) -> "DockerDaemon":
        if self.answers():
            return self
        self.host = f"unix://{self.socket}"
        if self.answers():  # one started by an earlier command of this project, still running
            return self
        ensure_host_tools(("dockerd", "docker"))
        if os.geteuid() != 0:
            raise ImageError("starting dockerd needs root; or set DOCKER_HOST to a daemon you may use")
        for folder in (self.state_dir / "data-root", self.state_dir / "logs", self.runtime_dir / "exec"):
            folder.mkdir(parents=True, exist_ok=True)
        self.socket.unlink(missing_ok=True)
        log = open(self.state_dir / "logs" / "dockerd.log", "a")  # noqa: SIM115 -- the daemon's, kept open
        # No bridge and no iptables: every container of the stack uses the host's network, and the
        # daemon changes nothing in the host's firewall.
        daemon = subprocess.Popen(["dockerd", "--storage-driver", "vfs", "--data-root", str(self.state_dir / "data-root"),
                          "--exec-root", str(self.runtime_dir / "exec"), "--host", self.host,
                                   "--pidfile", str(self.pidfile), "--iptables=false", "--ip-masq=false",
                                   "--bridge=none"], stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        deadline = time.monotonic() + timeout
        while not self.answers():
            if time.monotonic() > deadline or daemon.poll() is not None:
                exited = daemon.poll()
                if exited is None:
                    daemon.terminate()  # ours, and useless: do not leave it behind
                raise ImageError(f"dockerd did not answer on {self.host} within {timeout:.0f} s"
                                 + (f" (it exited with status {exited})" if exited is not None else "")
                                 + f"; see {self.state_dir / 'logs' / 'dockerd.log'}")
            time.sleep(0.5)
        self.started_here = True
        print(f"[images] dockerd started (vfs storage, {self.state_dir}); DOCKER_HOST={self.host}", flush=True)
        return self

    def stop(self, timeout: float = 30.0) -> None:
        if not self.started_here:
            return
        try:
            pid = int(self.pidfile.read_text())
        except (OSError, ValueError):
            return
        try:
            os.kill(pid, signal.SIGTERM)
        except ProcessLookupError:
            return
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                os.kill(pid, 0)
            except ProcessLookupError:
                break
            time.sleep(0.2)
        else:
            os.kill(pid, signal.SIGKILL)
        self.started_here = False
        print("[images] dockerd stopped", flush=True)

    def docker(self, *args: str | Path, capture: bool = True, check: bool = True) -> subprocess.CompletedProcess:
        return run(["docker", *args], env=self.env, capture=capture, check=check)

    def image_exists(self, tag: str) -> bool:
        return self.docker("image", "inspect", tag, check=False).returncode == 0

    def image_size(self, tag: str) -> int:
        return int(self.docker("image", "inspect", "--format", "{{.Size}}", tag).stdout.strip())


# ---------------------------------------------------------------- wheelhouse and base images


def gather_wheelhouse(dest: Path = WHEELHOUSE, spec: ImagesSpec | None = None) -> Path:
    """Download every wheel the images need into ``dest`` (pinned by requirements.lock)."""
    spec = spec or load_spec()
    dest.mkdir(parents=True, exist_ok=True)
    print(f"[images] gathering the wheelhouse in {dest}", flush=True)
    run([sys.executable, "-m", "pip", "download", "--disable-pip-version-check", "-q", "--dest", dest,
         "-c", ROOT / "requirements.lock", *spec.wheelhouse_requirements()], log=STATE_DIR / "logs" / "wheelhouse.log")
    wheels = sorted(dest.glob("*.whl"))
    print(f"[images] wheelhouse: {len(wheels)} wheels, {sum(w.stat().st_size for w in wheels) / 2**20:.0f} MiB",
          flush=True)
    return dest


def make_base_images(daemon: DockerDaemon, *, suite: str = DEBIAN_SUITE, mirror: str = DEBIAN_MIRROR,
                     rebuild: bool = False) -> None:
    """``hplan/base:<suite>`` and ``hplan/base-build:<suite>`` from debootstrap (kept once made)."""
    if not rebuild and daemon.image_exists(BASE_IMAGE) and daemon.image_exists(BUILD_BASE_IMAGE):
        return
    ensure_host_tools(("debootstrap",))
    runtime, build = STATE_DIR / "rootfs-runtime", STATE_DIR / "rootfs-build"
    for folder in (runtime, build):
        if folder.exists():
            shutil.rmtree(folder)
    print(f"[images] debootstrap {suite} (minbase + {', '.join(RUNTIME_PACKAGES)})", flush=True)
    run(["debootstrap", "--variant=minbase", f"--include={','.join(RUNTIME_PACKAGES)}", suite, runtime, mirror],
        log=STATE_DIR / "logs" / "debootstrap.log")
    run(["cp", "-a", runtime, build])
    shutil.copy("/etc/resolv.conf", build / "etc" / "resolv.conf")
    print(f"[images] adding {', '.join(BUILD_PACKAGES)} for the build stage", flush=True)
    run(["chroot", build, "apt-get", "install", "-y", "--no-install-recommends", *BUILD_PACKAGES],
        env=dict(os.environ, DEBIAN_FRONTEND="noninteractive"), log=STATE_DIR / "logs" / "chroot-apt.log")
    for folder, tag in ((runtime, BASE_IMAGE), (build, BUILD_BASE_IMAGE)):
        for cache in ("var/cache/apt/archives", "var/lib/apt/lists"):
            for entry in (folder / cache).glob("*"):
                if entry.is_file():
                    entry.unlink()
        (folder / "etc" / "resolv.conf").write_text("")  # the builder's resolver is not the image's
        tar = subprocess.Popen(["tar", "-C", str(folder), "-c", "."], stdout=subprocess.PIPE)
        subprocess.run(["docker", "import", "-c", 'CMD ["python3"]', "-", tag], stdin=tar.stdout, env=daemon.env,
                       check=True, capture_output=True)
        if tar.wait() != 0:
            raise ImageError(f"tar of {folder} failed")
        print(f"[images] {tag}: {daemon.image_size(tag) / 1e6:.0f} MB", flush=True)


# ---------------------------------------------------------------- the images


def build_images(daemon: DockerDaemon, names: Sequence[str], *, tag: str = "latest", supervision_jit: bool = True,
                 base_image: str = BASE_IMAGE, build_base_image: str = BUILD_BASE_IMAGE) -> dict[str, int]:
    """Build docker/Dockerfile for each image; their sizes in bytes."""
    spec = load_spec()
    unknown = [n for n in names if n not in spec.images]
    if unknown:
        raise ImageError(f"unknown image(s) {', '.join(unknown)}; docker/images.yaml has {', '.join(spec.images)}")
    if not any(WHEELHOUSE.glob("*.whl")):
        raise ImageError(f"the wheelhouse {WHEELHOUSE} is empty: run `hplan images wheelhouse` first")
    sizes = {}
    # One value of IMAGES for all targets: the build stage is built once and shared by every target.
    selected = ",".join(names)
    for name in names:
        started = time.monotonic()
        print(f"[images] building hplan/{name}:{tag}", flush=True)
        run(["docker", "build", "-f", DOCKERFILE, "--build-arg", f"IMAGE={name}", "--build-arg", f"BASE_IMAGE={base_image}",
             "--build-arg", f"BUILD_BASE_IMAGE={build_base_image}", "--build-arg", f"IMAGES={selected}",
             "--build-arg", f"SUPERVISION_JIT={int(supervision_jit)}", "-t", f"hplan/{name}:{tag}", ROOT],
            env=daemon.env, log=STATE_DIR / "logs" / f"build-{name}.log")
        sizes[name] = daemon.image_size(f"hplan/{name}:{tag}")
        print(f"[images] hplan/{name}:{tag}: {sizes[name] / 1e6:.0f} MB ({time.monotonic() - started:.0f} s)",
              flush=True)
    return sizes


def size_table(sizes: dict[str, int]) -> str:
    """The images and their sizes, as a Markdown table."""
    lines = ["| image | size |", "|---|---:|"]
    lines += [f"| hplan/{name} | {size / 1e6:.0f} MB |" for name, size in sizes.items()]
    return "\n".join(lines)


def write_sizes(sizes: dict[str, int], path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({f"hplan/{name}": size for name, size in sizes.items()}, indent=2) + "\n")
