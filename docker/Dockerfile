# One image per node of the stack, plus the simulator and a recorder for bench tests.
#
#   docker build -f docker/Dockerfile --build-arg IMAGE=<image> -t hplan/<image> .   (context: the repository root)
#
# `hplan images build` builds them all offline (README.md, "Containers"): it passes BASE_IMAGE and
# BUILD_BASE_IMAGE made with debootstrap, and the wheelhouse in build/wheelhouse. Elsewhere the
# defaults (the public Python 3.11 slim Debian image) build with no changes, given the wheelhouse.
#
# Layout: one build stage compiles planning_msgs once and makes every image's virtual environment
# (docker/images.yaml says what each holds); each image's runtime stage copies its own, and
# nothing else, onto the slim base. A built venv is copied rather than wheels installed again in
# the runtime stage: the runtime stage then needs neither pip nor the wheelhouse nor a compiler,
# and planning_msgs (a CMake build, not a wheel) travels in the same copy.
ARG BASE_IMAGE=python:3.11-slim-bookworm
ARG BUILD_BASE_IMAGE=python:3.11-slim-bookworm

FROM ${BUILD_BASE_IMAGE} AS build
# The public slim image has no C compiler (planning_msgs and the supervision's JIT cache need one).
# Offline, BUILD_BASE_IMAGE already carries it, and nothing is fetched.
RUN if ! command -v cc >/dev/null; then \
      apt-get update && apt-get install -y --no-install-recommends build-essential && rm -rf /var/lib/apt/lists/*; \
    fi
# 1 (default): the supervision image carries its JIT libraries, compiled here (about 2 minutes), so
# that it starts in under a second; 0: it solves on CasADi's SX virtual machine.
ARG SUPERVISION_JIT=1
ARG IMAGES=all
# One COPY and one RUN: on the vfs storage driver every step copies the whole filesystem, and this
# stage grows to several GB (measured: splitting it into eight steps, so that a code edit would
# redo only the second half, made a cold build take 16 minutes instead of 9).
# .dockerignore selects what comes in: the sources, the lock, the wheelhouse (build/wheelhouse).
COPY . /src
RUN python3 /src/docker/build_venvs.py environments --only "${IMAGES}" \
    && /opt/hplan/build-venv/bin/python /src/docker/build_venvs.py sources --only "${IMAGES}" \
        --supervision-jit "${SUPERVISION_JIT}"

# What every image shares: a user without privileges, the environment, the liveness check.
FROM ${BASE_IMAGE} AS runtime
RUN useradd --system --uid 10001 --user-group --no-create-home --home-dir /nonexistent hplan \
    && mkdir -p /run/hplan /var/log/hplan /var/lib/hplan/events /var/lib/hplan/recordings \
    && chown hplan:hplan /run/hplan /var/log/hplan /var/lib/hplan/events /var/lib/hplan/recordings
# ROS settings come from the environment (compose sets them; these are the defaults of a lone container).
ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    ROS_LOG_DIR=/var/log/hplan \
    ROS_HOME=/var/log/hplan \
    ROS_DOMAIN_ID=0 \
    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST \
    RMW_IMPLEMENTATION=rmw_fastrtps_cpp \
    HPLAN_HEARTBEAT=/run/hplan/heartbeat
USER hplan
WORKDIR /var/lib/hplan
# Healthy while the process has published within HPLAN_HEALTH_MAX_AGE seconds (default 2).
HEALTHCHECK --interval=5s --timeout=4s --start-period=60s --retries=3 \
    CMD ["/opt/hplan/venv/bin/python", "-m", "planning_common.container", "health"]
ENTRYPOINT ["/opt/hplan/venv/bin/python", "-m", "planning_common.container", "run"]

# The image itself: the runtime stage plus the one image folder IMAGE names.
FROM runtime AS image
ARG IMAGE
COPY --from=build /opt/hplan/images/${IMAGE} /opt/hplan/
