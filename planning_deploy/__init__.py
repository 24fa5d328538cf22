"""Tooling for the stack's container images (``hplan images``): the wheelhouse, the base images, the
builds, a Docker daemon of the project's own for local bring-up. Not deployed: no node imports it."""
