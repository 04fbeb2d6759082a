"""Jaxonomy 3.1 compatibility: modules and namespaces (API-GAPS.md section 2)."""

from __future__ import annotations

import logging as std_logging
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxonomy as jx
from jaxonomy.framework.errors import OptionsError


def test_numpy_api_is_the_backend_proxy():
    from jaxonomy.backend import DEFAULT_BACKEND, numpy_api as npa

    assert npa is jx.backend
    assert npa.active_backend == DEFAULT_BACKEND == "jax"
    assert npa.ndarray is jnp.ndarray and npa.float64 is jnp.float64
    np.testing.assert_allclose(npa.linspace(0.0, 1.0, 5), np.linspace(0.0, 1.0, 5))


def test_control_flow_on_the_backend():
    from jaxonomy.backend import cond, fori_loop, scan, while_loop

    assert float(cond(False, lambda x: x + 1.0, lambda x: x - 1.0, 1.0)) == 0.0
    carry, ys = scan(lambda c, x: (c + x, c), 0.0, jnp.arange(4.0))
    assert float(carry) == 6.0 and list(np.asarray(ys)) == [0.0, 0.0, 1.0, 3.0]
    assert int(fori_loop(0, 5, lambda i, c: c + i, 0)) == 10
    assert int(while_loop(lambda c: c < 7, lambda c: c + 2, 0)) == 8
    assert jx.backend.scan is scan and jx.backend.jit is jax.jit


def test_backend_module_exports_the_solver_names():
    import jaxonomy.backend as backend_module  # noqa: F401  (the proxy: read the module from sys.modules)
    import sys

    module = sys.modules["jaxonomy.backend"]
    from jaxonomy.simulation.runners import ODESolver, ODESolverOptions

    assert module.ODESolver is ODESolver and module.ODESolverOptions is ODESolverOptions
    with pytest.raises(AttributeError, match="has no attribute 'nope'"):
        module.nope


def test_numpy_backend_points_to_enable_tracing():
    with pytest.raises(OptionsError, match=r"set_backend\('numpy'\).*enable_tracing=False"):
        jx.set_backend("numpy")
    with pytest.raises(OptionsError, match="math_backend='numpy' is not available.*enable_tracing=False"):
        jx.SimulatorOptions(math_backend="numpy")


def test_logging_module(tmp_path):
    from jaxonomy import logging

    assert logging.logger is std_logging.getLogger("jaxonomy")
    path = tmp_path / "test.log"
    logging.set_file_handler(str(path))
    try:
        with logging.scope_logging("INFO"):
            logging.logger.info("visible %d", 1)
            logging.logger.debug("hidden")
        assert logging.logger.level == std_logging.NOTSET
        logging.set_log_level("DEBUG", pkg="simulation")
        assert std_logging.getLogger("jaxonomy.simulation").level == std_logging.DEBUG
        std_logging.getLogger("jaxonomy.simulation").debug("from the child", **logging.logdata(t=0.5))
    finally:
        logging.unset_file_handler()
        logging.set_log_level("NOTSET", pkg="simulation")
    text = path.read_text()
    assert "visible 1" in text and "hidden" not in text and "from the child" in text
    with pytest.raises(ValueError, match="unknown log level 'LOUD'"):
        logging.set_log_level("LOUD")


def test_logdata_attaches_to_the_record():
    from jaxonomy import logging

    records = []

    class Keep(std_logging.Handler):
        def emit(self, record):
            records.append(record)

    handler = Keep()
    logging.logger.addHandler(handler)
    try:
        with logging.scope_logging("DEBUG"):
            logging.logger.debug("step", **logging.logdata(block="plant", t=0.1))
    finally:
        logging.logger.removeHandler(handler)
    assert records[0].jaxonomy_data == {"block": "plant", "t": 0.1}


def test_logging_docstring_example_runs():
    from jaxonomy import logging

    (code,) = re.findall(r"```python\n(.*?)```", logging.__doc__, flags=re.S)
    try:
        exec(code, {})
    finally:
        logging.unset_stream_handler()
        logging.set_log_level("NOTSET", pkg="simulation")


def test_logging_environment(monkeypatch):
    from jaxonomy import logging

    monkeypatch.setenv("LOG_LEVEL", "ERROR")
    monkeypatch.setenv("LOG_LEVELS", "analysis=DEBUG")
    try:
        logging._configure_from_environment()
        assert logging.logger.level == std_logging.ERROR
        assert std_logging.getLogger("jaxonomy.analysis").level == std_logging.DEBUG
        monkeypatch.setenv("LOG_LEVELS", "analysis")
        with pytest.raises(ValueError, match="must be pkg=LEVEL"):
            logging._configure_from_environment()
    finally:
        logging.set_log_level("NOTSET")
        logging.set_log_level("NOTSET", pkg="analysis")


def test_containers_import_from_the_framework():
    from jaxonomy import library
    from jaxonomy.framework import (
        EnabledMode,
        EnabledStateMode,
        EnabledSubsystem,
        ForEach,
        ForLoop,
        TriggerEdge,
        TriggeredSubsystem,
        WhileLoop,
    )

    for cls in (EnabledMode, EnabledStateMode, EnabledSubsystem, ForEach, ForLoop, TriggerEdge,
                TriggeredSubsystem, WhileLoop):
        assert getattr(library, cls.__name__) is cls
    import jaxonomy.framework as fw

    with pytest.raises(AttributeError, match="has no attribute 'NoSuchBlock'"):
        fw.NoSuchBlock


def test_simulation_subpackage_exports():
    import jaxonomy.simulation as sim

    for name in ("event_time_gradient", "event_time_jacobian", "simulate_batch", "Simulator", "ResultsOptions",
                 "Decay", "SimulationError", "ODESolver"):
        assert getattr(sim, name) is not None, name
    assert sim.event_time_gradient is jx.event_time_gradient and sim.Simulator is jx.Simulator
    assert [n for n in sim.__all__ if not hasattr(sim, n)] == []
    with pytest.raises(AttributeError, match="has no attribute 'nothing'"):
        sim.nothing
