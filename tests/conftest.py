"""Shared test set-up: float64 everywhere, deterministic and quiet."""

from __future__ import annotations

import os

os.environ.setdefault("JAX_ENABLE_X64", "true")
# One BLAS thread: small dense solves from several test processes on 2 cores
# otherwise fight over the cores (10-60 ms per call instead of under 1 ms).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MPLBACKEND", "Agg")

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import jaxonomy  # noqa: E402,F401
