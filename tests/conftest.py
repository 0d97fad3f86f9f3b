"""Shared test settings: CPU, small images. Tests marked `slow` run with `make test-slow`."""

import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")
