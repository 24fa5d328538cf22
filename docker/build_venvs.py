#!/usr/bin/env python3
"""The build stage of docker/Dockerfile: planning_msgs once, then one virtual environment per image.

    build_venvs.py environments [--only A,B]                  # needs the wheelhouse, lock, planning_msgs
    build_venvs.py sources [--only A,B] [--supervision-jit 0|1]   # needs the repository's packages

1. ``environments``: ``/opt/hplan/build-venv`` with the ROS build tools and planning_msgs built into
   it; then ``/opt/hplan/images/<image>/venv`` for every image (or those of ``--only``), with its
   requirements and planning_msgs;
2. ``sources``: each image's packages, the shipped model where asked, the supervision's JIT cache,
   and ``image.json``.

Everything installs with ``pip install --no-index`` from the wheelhouse in /wheels, at the versions
of requirements.lock: nothing is fetched. planning_msgs is built with the project's own recipe
(``tools/setup_env.py``) into the build venv; its installed files (the install manifest, without
the C headers and CMake files that only a build needs) are copied into each image's venv at the
same relative places, where the ROS wheels' loader finds them (``sys.prefix``-relative).

Each image folder is what its runtime stage copies to /opt/hplan: the venv (made with the base
image's python3, so it runs there), the repository packages the image lists (found through a
``.pth`` file), the shipped model where asked, a prebuilt JIT cache for the supervision, and
``image.json``, which tells ``planning_common.container`` what to start.

``environments`` starts under the base image's python3 (standard library only) and goes on under the
build venv, which has PyYAML to read docker/images.yaml; ``sources`` runs under the build venv.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

SOURCE = Path(os.environ.get("HPLAN_SOURCE", "/src"))
WHEELS = Path(os.environ.get("HPLAN_WHEELS", "/src/build/wheelhouse"))
ROOT = Path(os.environ.get("HPLAN_BUILD_ROOT", "/opt/hplan"))
BUILD_VENV = ROOT / "build-venv"
IMAGES = ROOT / "images"
#: Where an image's folder lies in its runtime stage (the Dockerfile copies it there).
RUNTIME_ROOT = Path("/opt/hplan")
PIP_VERSION = "26.3"  # as tools/setup_env.py
MSGS_FILES = ROOT / "planning_msgs.files"  # planning_msgs' installed files, relative to the venv
#: Installed files of planning_msgs that a running node does not need.
BUILD_ONLY = ("include/", "share/planning_msgs/cmake/")


def run(*cmd: str | Path) -> None:
    print("+", " ".join(str(c) for c in cmd), flush=True)
    subprocess.run([str(c) for c in cmd], check=True)


def pip_install(venv: Path, *requirements: str) -> None:
    """Install from the wheelhouse only, pinned by the lock."""
    run(venv / "bin" / "python", "-m", "pip", "install", "--disable-pip-version-check", "--no-cache-dir", "-q",
        "--no-index", "--find-links", WHEELS, "-c", SOURCE / "requirements.lock", *requirements)


def make_venv(venv: Path) -> None:
    run("python3", "-m", "venv", venv)
    run(venv / "bin" / "python", "-m", "pip", "install", "--disable-pip-version-check", "--no-cache-dir", "-q",
        "--no-index", "--find-links", WHEELS, f"pip=={PIP_VERSION}")


def load_spec() -> dict:
    import yaml  # the build venv's

    return yaml.safe_load((SOURCE / "docker" / "images.yaml").read_text())


def build_planning_msgs() -> None:
    make_venv(BUILD_VENV)
    pip_install(BUILD_VENV, "PyYAML")
    # The rest of this step needs the spec: run it under the build venv.
    run(BUILD_VENV / "bin" / "python", Path(__file__).resolve(), "planning-msgs-in-venv")


def build_planning_msgs_in_venv() -> None:
    spec = load_spec()
    pip_install(BUILD_VENV, *spec["common_requirements"], *spec["build_requirements"])
    sys.path.insert(0, str(SOURCE / "tools"))
    import setup_env  # the project's own recipe: the same cmake invocation as `make setup`

    interpreter = setup_env.probe_interpreter(str(BUILD_VENV / "bin" / "python"))
    setup_env.ensure_planning_msgs(BUILD_VENV, interpreter)
    manifest = SOURCE / "build" / "planning_msgs" / "install_manifest.txt"
    files = []
    for line in manifest.read_text().split():
        relative = Path(line).relative_to(BUILD_VENV).as_posix()
        if not relative.startswith(BUILD_ONLY):
            files.append(relative)
    MSGS_FILES.write_text("\n".join(files) + "\n")
    print(f"planning_msgs: {len(files)} runtime files", flush=True)


def copy_planning_msgs(venv: Path) -> None:
    for relative in MSGS_FILES.read_text().split():
        target = venv / relative
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(BUILD_VENV / relative, target)


def copy_packages(image: dict, folder: Path) -> None:
    source = folder / "src"
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    for package in image["packages"]:
        shutil.copytree(SOURCE / package, source / package, ignore=ignore)
    if image.get("models"):
        # behavior_planner_node finds its shipped model beside its package (models/<name>).
        shutil.copytree(SOURCE / "models", source / "models", ignore=shutil.ignore_patterns("evaluation*.json"))
    site = next((folder / "venv" / "lib").glob("python3.*")) / "site-packages"
    (site / "hplan-src.pth").write_text(f"{RUNTIME_ROOT / 'src'}\n")
    # Byte-compile now: the root filesystem is read-only at run time.
    run(folder / "venv" / "bin" / "python", "-m", "compileall", "-q", "-j", "0", source)


def make_environment(name: str, image: dict, spec: dict) -> None:
    folder = IMAGES / name
    if folder.exists():
        shutil.rmtree(folder)
    make_venv(folder / "venv")
    pip_install(folder / "venv", *spec["common_requirements"], *image["requirements"])
    # pip itself is not needed at run time.
    run(folder / "venv" / "bin" / "python", "-m", "pip", "uninstall", "-y", "-q", "pip")
    copy_planning_msgs(folder / "venv")
    print(f"{name}: environment ready", flush=True)


def add_sources(name: str, image: dict, supervision_jit: bool) -> None:
    folder = IMAGES / name
    for leftover in ("src", "jit-cache"):
        if (folder / leftover).exists():
            shutil.rmtree(folder / leftover)
    copy_packages(image, folder)
    defaults: list[str] = []
    if image.get("node") == "trajectory_supervision" and supervision_jit:
        cache = folder / "jit-cache"
        # The build venv lacks CasADi; the image's own venv compiles with the image's own CasADi.
        run(folder / "venv" / "bin" / "python", "-c", "import sys; sys.path.insert(0, sys.argv[1]); "
            "from trajectory_supervision_node.jit import main; sys.exit(main([sys.argv[2]]))", folder / "src", cache)
        defaults += ["-p", "solver.jit:=true", "-p", f"solver.jit_cache_dir:={RUNTIME_ROOT / 'jit-cache'}"]
    described = {"image": name, "node": image.get("node"), "module": image.get("module"),
                 "command": image.get("command"), "default_arguments": defaults}
    (folder / "image.json").write_text(json.dumps(described, indent=2) + "\n")
    print(f"{name}: ready", flush=True)


def selected_images(spec: dict, only: str) -> list[str]:
    wanted = list(spec["images"]) if only == "all" else [n for n in only.split(",") if n]
    unknown = [n for n in wanted if n not in spec["images"]]
    if unknown:
        raise SystemExit(f"unknown image(s) {unknown}; docker/images.yaml has {sorted(spec['images'])}")
    return wanted


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("step", choices=("environments", "planning-msgs-in-venv", "environments-in-venv", "sources"))
    parser.add_argument("--only", default="all", help="comma-separated image names (default: all)")
    parser.add_argument("--supervision-jit", default="1", choices=("0", "1"))
    args = parser.parse_args()
    if args.step == "environments":
        build_planning_msgs()
        run(BUILD_VENV / "bin" / "python", Path(__file__).resolve(), "environments-in-venv", "--only", args.only)
    elif args.step == "planning-msgs-in-venv":
        build_planning_msgs_in_venv()
    elif args.step == "environments-in-venv":
        spec = load_spec()
        IMAGES.mkdir(parents=True, exist_ok=True)
        for name in selected_images(spec, args.only):
            make_environment(name, spec["images"][name], spec)
    else:
        spec = load_spec()
        for name in selected_images(spec, args.only):
            add_sources(name, spec["images"][name], args.supervision_jit == "1")
    return 0


if __name__ == "__main__":
    sys.exit(main())
