"""``hplan images``: the stack's container images, built offline, and their test here.

    hplan images wheelhouse        # every wheel the images need -> build/wheelhouse (the only download)
    hplan images build [--image NAME ...]   # base images (debootstrap), then the images, offline; sizes
    hplan images test              # build everything, then run the stack in containers (make images-test)

The logic is in ``planning_deploy.images``; the container tests in tests/containers.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time

import click


def _names(images: tuple[str, ...]) -> list[str]:
    from planning_deploy.images import load_spec

    return list(images) or list(load_spec().images)


def _build(images: list[str], tag: str, supervision_jit: bool, daemon) -> dict[str, int]:
    from planning_deploy.images import WHEELHOUSE, gather_wheelhouse, make_base_images, build_images

    if not any(WHEELHOUSE.glob("*.whl")):
        gather_wheelhouse()
    make_base_images(daemon)
    return build_images(daemon, images, tag=tag, supervision_jit=supervision_jit)


def _report(sizes: dict[str, int]) -> None:
    from planning_deploy.images import STATE_DIR, size_table, write_sizes

    click.echo(size_table(sizes))
    if "behavior-planner" in sizes and "behavior-planner-torch" in sizes:
        without, with_torch = sizes["behavior-planner"], sizes["behavior-planner-torch"]
        click.echo(f"behaviour planner: {without / 1e6:.0f} MB with ONNX Runtime only, {with_torch / 1e6:.0f} MB with "
                   f"torch too ({with_torch / without:.2f}x)")
    write_sizes(sizes, STATE_DIR / "sizes.json")


@click.group()
def images() -> None:
    """The stack's container images: one per node, plus the simulator and a recorder (docker/)."""


@images.command("wheelhouse")
def wheelhouse() -> None:
    """Download every wheel the images need into build/wheelhouse (pinned by requirements.lock)."""
    from planning_deploy.images import ImageError, gather_wheelhouse

    try:
        gather_wheelhouse()
    except ImageError as error:
        raise click.ClickException(str(error)) from None


_IMAGE_OPTION = click.option("--image", "image_names", multiple=True, metavar="NAME",
                             help="only this image (repeatable; default: all of docker/images.yaml)")
_TAG_OPTION = click.option("--tag", default="latest", show_default=True, help="the images' tag")
_JIT_OPTION = click.option("--supervision-jit/--no-supervision-jit", default=True, show_default=True,
                           help="prebuild the supervision's JIT cache into its image (about 2 min of compiling)")


@images.command("build")
@_IMAGE_OPTION
@_TAG_OPTION
@_JIT_OPTION
@click.option("--keep-daemon", is_flag=True, help="leave a dockerd started by this command running")
def build(image_names: tuple[str, ...], tag: str, supervision_jit: bool, keep_daemon: bool) -> None:
    """Build the images offline: wheelhouse (if empty), base images from debootstrap, then each image.

    Uses the Docker daemon that DOCKER_HOST names, else starts one (vfs storage, under build/docker).
    """
    from planning_deploy.images import DockerDaemon, ImageError

    daemon = DockerDaemon()
    try:
        daemon.start()
        _report(_build(_names(image_names), tag, supervision_jit, daemon))
        if keep_daemon and daemon.started_here:
            daemon.started_here = False  # not ours to stop any more
            click.echo(f"dockerd keeps running: export DOCKER_HOST={daemon.host}")
    except ImageError as error:
        raise click.ClickException(str(error)) from None
    finally:
        daemon.stop()


@images.command("test")
@_IMAGE_OPTION
@_JIT_OPTION
@click.option("--pytest-args", default="", help="extra arguments for pytest (e.g. -k drive)")
@click.option("--skip-without-docker", is_flag=True,
              help="where no Docker daemon can be had (not root, dockerd cannot start), say why and exit 0 "
                   "instead of failing (CI); once a daemon runs, every failure fails")
def test(image_names: tuple[str, ...], supervision_jit: bool, pytest_args: str, skip_without_docker: bool) -> None:
    """Build the images, then run the container tests (tests/containers, marker `containers`): the stack in
    containers against the simulator, from a fresh daemon state to everything stopped again."""
    import shlex

    from planning_deploy.images import ROOT, DockerDaemon, ImageError, ensure_host_tools

    started = time.monotonic()
    daemon = DockerDaemon()
    try:
        daemon.start()
    except ImageError as error:
        if not skip_without_docker:
            raise click.ClickException(str(error)) from None
        click.echo(f"[images] SKIPPED, no Docker daemon here: {error}")
        return
    try:
        # The container tests bring the stack up with docker-compose: installed before the build, so that a
        # machine without it fails in seconds, not after the images are built.
        ensure_host_tools(("docker-compose",))
        _report(_build(_names(image_names), "latest", supervision_jit, daemon))
        click.echo(f"[images] images built in {time.monotonic() - started:.0f} s; running the container tests")
        env = dict(os.environ, DOCKER_HOST=daemon.host, HPLAN_CONTAINER_TESTS="required",
                   HPLAN_CONTAINER_IMAGES=",".join(_names(image_names)))
        status = subprocess.run([sys.executable, "-m", "pytest", "-m", "containers", "-p", "no:cacheprovider",
                                 str(ROOT / "tests" / "containers"), *shlex.split(pytest_args)], env=env).returncode
    except ImageError as error:
        raise click.ClickException(str(error)) from None
    finally:
        daemon.stop()
    click.echo(f"[images] hplan images test took {time.monotonic() - started:.0f} s")
    if status != 0:
        raise click.ClickException(f"container tests failed (pytest exit {status})")


COMMANDS = (images,)
