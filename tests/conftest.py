"""Shared test set-up: float64 everywhere, deterministic and quiet."""

from __future__ import annotations

import os

os.environ.setdefault("JAX_ENABLE_X64", "true")
os.environ.setdefault("MPLBACKEND", "Agg")

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import jaxonomy  # noqa: E402,F401
