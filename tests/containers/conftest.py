"""Container tests (marker ``containers``): a compose project of this process's own, on the Docker daemon
that DOCKER_HOST names, with the images `hplan images test` built; removed whatever happens."""

from __future__ import annotations

import os

import pytest

from planning_deploy.stack import ComposeProject


def unavailable(reason: str) -> None:
    """Under `hplan images test` (HPLAN_CONTAINER_TESTS=required) a failure, elsewhere a skip."""
    if os.environ.get("HPLAN_CONTAINER_TESTS") == "required":
        pytest.fail(reason)
    pytest.skip(reason)


def require_images(compose: ComposeProject, images: tuple[str, ...]) -> None:
    """Skip when this run built other images only (``hplan images test --image ...``, as in CI); fail
    when images it should have built are absent."""
    selected = [name for name in os.environ.get("HPLAN_CONTAINER_IMAGES", "").split(",") if name]
    if selected and not set(images) <= set(selected):
        pytest.skip(f"needs images {', '.join(sorted(set(images) - set(selected)))}, not built in this run")
    missing = [name for name in images
               if compose.docker("image", "inspect", f"hplan/{name}:latest", check=False).returncode != 0]
    if missing:
        unavailable(f"images not built: {', '.join(missing)} (hplan images build)")


@pytest.fixture(scope="module")
def compose_project(request):
    """``compose_project(images, **environment)``: a project named after this process and module."""
    projects: list[ComposeProject] = []

    def make(images: tuple[str, ...], **environment: str) -> ComposeProject:
        if not os.environ.get("DOCKER_HOST"):
            unavailable("no Docker daemon (DOCKER_HOST unset): `make images-test` builds the images and runs these")
        env = dict(os.environ, **environment)
        env.setdefault("ROS_DOMAIN_ID", "0")
        name = f"hplantest{os.getpid()}{request.module.__name__.rsplit('.', 1)[-1].replace('_', '')}"
        compose = ComposeProject(name, env)
        require_images(compose, images)
        projects.append(compose)
        return compose

    yield make
    for compose in projects:
        compose.down()
