"""Small plain-data operations for the worker-process tests (top-level, picklable)."""

from __future__ import annotations

import os
import signal
import time

from mcp_server.worker import worker_operation


@worker_operation
def add(a: float, b: float) -> dict:
    return {"sum": a + b, "pid": os.getpid()}


@worker_operation
def sleep_forever() -> None:
    while True:
        time.sleep(1.0)


@worker_operation
def abort() -> None:
    os.kill(os.getpid(), signal.SIGABRT)


@worker_operation
def grow(mb: int) -> int:
    blocks = []
    for _ in range(mb):
        blocks.append(bytearray(2**20))
        for i in range(0, 2**20, 4096):  # touch every page so it is resident
            blocks[-1][i] = 1
    return len(blocks)


@worker_operation
def fail_user() -> None:
    from jaxonomy.framework.errors import ParameterError

    raise ParameterError("Gain 'k': gain must be finite; set a number")


@worker_operation
def fail_internal() -> None:
    raise RuntimeError("boom inside")


@worker_operation
def jax_sum(n: int) -> float:
    import jax.numpy as jnp

    return float(jnp.sum(jnp.arange(n, dtype=jnp.float64)))


_HELD: list[bytearray] = []


@worker_operation
def hold(mb: int) -> int:
    """Keep `mb` MB resident in the worker after the call (as a cache of compiled models would)."""
    block = bytearray(mb * 2**20)
    for i in range(0, len(block), 4096):  # touch every page so it is resident
        block[i] = 1
    _HELD.append(block)
    return os.getpid()
