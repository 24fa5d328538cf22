# The two commands a newcomer needs: `make demo` and `make test`.
# Both run `make setup` first (idempotent: a no-op in well under a second when
# nothing changed). Everything that touches ROS runs through `hplan isolate`,
# which keeps DDS discovery on localhost and gives the run its own domain id.

PYTHON ?= python3
VENV := .venv
HPLAN := $(VENV)/bin/hplan
PYTEST := $(VENV)/bin/python -m pytest

export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST

.PHONY: setup demo test test-long test-under-load images-test images-smoke lock clean

setup:
	@$(PYTHON) tools/setup_env.py

demo: setup
	@$(HPLAN) isolate -- $(HPLAN) demo

# pytest's exit status 5 ("no tests collected") fails here like any other non-zero status.
test: setup
	@$(HPLAN) isolate -- $(PYTEST) tests

# The slow tier: long closed-loop runs, JIT builds, solver parity.
test-long: setup
	@$(HPLAN) isolate -- $(PYTEST) tests -m long; status=$$?; \
	if [ $$status -eq 5 ]; then echo "make test-long: the slow tier holds no tests yet (nothing to run)"; exit 0; fi; \
	exit $$status

# The stack in Docker containers: builds every image offline (wheelhouse, debootstrap base images,
# a dockerd of its own under build/docker), then runs tests/containers; stops what it started.
images-test: setup
	@$(HPLAN) isolate -- $(HPLAN) images test

# What CI runs of it: the two lightest images (no torch, no CasADi, no JIT cache) and their smoke test;
# where no Docker daemon can be started it says why and passes (a failure after that fails).
images-smoke: setup
	@$(HPLAN) isolate -- $(HPLAN) images test --image safety-fallback --image ackermann-controller --no-supervision-jit \
		--skip-without-docker

# `make test` twice in a row while busy loops keep every core occupied (hplan under-load).
test-under-load: setup
	@$(HPLAN) under-load --runs 2 -- $(MAKE) --no-print-directory test

lock:
	@$(PYTHON) tools/setup_env.py --lock

clean:
	rm -rf $(VENV) build
