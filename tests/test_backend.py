"""The `backend` numpy-API proxy and `set_backend`."""

from __future__ import annotations

import importlib
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxonomy.backend import backend, set_backend
from jaxonomy.framework.errors import OptionsError

# `jaxonomy.backend` is the proxy at the top level; the module is reached by name.
backend_module = importlib.import_module("jaxonomy.backend")


def test_docstring_example_runs():
    (code,) = re.findall(r"```python\n(.*?)```", backend_module.__doc__, flags=re.S)
    jx = type("jx", (), {"backend": backend})
    exec(code.replace("import jaxonomy as jx\n", ""), {"jx": jx})


def test_attributes_forward_to_jax_numpy():
    assert backend.name == "jax"
    assert backend.numpy is jnp
    assert backend.sin is jnp.sin and backend.float64 is jnp.float64 and backend.pi == np.pi
    x = backend.array([0.0, 1.0, 2.0])
    assert isinstance(x, jax.Array)
    np.testing.assert_allclose(backend.sin(x), np.sin([0.0, 1.0, 2.0]))
    assert "sin" in dir(backend) and "name" in dir(backend)
    assert repr(backend) == "<jaxonomy backend 'jax' (jax.numpy)>"


def test_traces_under_jit_and_grad():
    f = jax.jit(jax.grad(lambda x: backend.sum(backend.sin(x) ** 2)))
    x = jnp.array([0.3, 1.2])
    np.testing.assert_allclose(f(x), 2 * np.sin(x) * np.cos(x), rtol=1e-12)


def test_unknown_attribute_names_attribute_and_backend():
    with pytest.raises(AttributeError, match=r"backend 'jax' \(jax.numpy\) has no attribute 'not_a_function'"):
        backend.not_a_function
    assert not hasattr(backend, "nope")


def test_set_backend_accepts_jax_only():
    assert set_backend("jax") is None
    assert backend.name == "jax"
    for name in ("numpy", "torch", ""):
        with pytest.raises(OptionsError, match=rf"set_backend\({name!r}\): 'jax' is the only backend; the engine "
                                               "compiles every simulation with JAX"):
            set_backend(name)
    assert backend.name == "jax"
