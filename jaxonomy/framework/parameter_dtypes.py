"""The dtype of a dynamic parameter: declared from its value, promoted by a new one.

As in Jaxonomy 3.1 (and in JAX itself), a parameter given as a Python number is
*weakly typed* and an integer stays an integer, so a block's output follows its
signal: `Gain(2)` on an int32 signal gives int32, `Gain(2.0)` on a float32
signal float32, `Constant(3)` an int64. A NumPy or JAX value, or an explicit
`dtype=`, keeps its own (strong) dtype.

A new value for a parameter (`with_parameter`, `Parameter.set`, a value written
into a context, a tracer under `jax.grad`) is promoted with the old one, never
narrowed (`promoted_type`): `Gain(2)` swept, fitted or differentiated with 0.5
becomes a float parameter instead of truncating to 0, and a float64 parameter
given a NumPy float32 stays float64. A weakly typed parameter stays weak where
the promoted dtype is the old one or a Python number's, so a NumPy float64 for
a parameter declared as `2` or `2.0` runs the same compiled program as a Python
float does; only a change of dtype makes a new one.

Time and continuous states are float64 whatever the parameters are (an engine
decision, docs/compat.md).
"""

from __future__ import annotations

import functools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["declared_value", "parameter_type", "promoted_type", "promoted_value", "weak_scalar"]

_PY_SCALARS = (bool, int, float, complex)
_WEAK_SPEC = {"i": int, "f": float, "c": complex}  # what JAX reads as a weak dtype of that kind


def declared_value(value: Any, dtype: Any = None) -> Any:
    """A dynamic parameter's default as an array: a Python number weakly typed (an int stays
    an int), a NumPy/JAX value with its dtype, `dtype` (when given) strong."""
    if dtype is not None:
        return jnp.asarray(value, dtype=dtype)
    return jnp.asarray(value)


def parameter_type(value: Any) -> tuple[np.dtype, bool]:
    """(dtype, weakly typed) of a parameter value: a Python number is weak, a NumPy value
    strong, a JAX array or tracer as it says."""
    if type(value) in _PY_SCALARS:
        if type(value) is bool:
            return np.dtype(bool), False
        return _python_dtype(value), True
    return np.dtype(value.dtype), bool(getattr(value, "weak_type", False))


def _python_dtype(value: Any) -> np.dtype:
    """The dtype JAX gives a Python int, float or complex (int64/float64/complex128 under x64)."""
    return np.dtype(jax.dtypes.canonicalize_dtype(
        {int: np.int64, float: np.float64, complex: np.complex128}[type(value)]))


def _spec(dtype: np.dtype, weak: bool) -> Any:
    """What `jax.dtypes.result_type` reads as this type (a Python type stands for a weak one)."""
    return _WEAK_SPEC.get(dtype.kind, dtype) if weak else dtype


def promoted_type(old: tuple[np.dtype, bool], value: Any) -> tuple[np.dtype, bool]:
    """(dtype, weak) of `value` given for a parameter of type `old` (`parameter_type`), never
    narrower than either: a weakly typed value (a Python number) promotes with the old type as
    JAX promotes it (`Gain(2)` given 0.5: weak float64; a float32 parameter given 0.5 stays
    float32); a strongly typed one as NumPy promotes the two dtypes (a float64 parameter given
    a NumPy float32 stays float64). A weakly typed parameter stays weak where the dtype is the
    old one or a Python number's, so a NumPy float64 for `Gain(2)` runs the program 0.5 compiled."""
    return _promoted(old[0], old[1], *parameter_type(value), jax.config.jax_enable_x64)


@functools.lru_cache(maxsize=512)
def _promoted(old_dtype: np.dtype, old_weak: bool, dtype: np.dtype, weak: bool, x64: bool) -> tuple[np.dtype, bool]:
    """`promoted_type` on types alone (a pure function of them, memoised: JAX's promotion
    costs some 5 us, and `with_parameter` runs it for every value)."""
    if weak:
        dtype, weak = jax.dtypes.result_type(_spec(old_dtype, old_weak), _spec(dtype, True),
                                             return_weak_type_flag=True)
        dtype = np.dtype(dtype)
    else:
        dtype, weak = np.promote_types(old_dtype, dtype), False
    if dtype == old_dtype or (old_weak and dtype == _default_dtype(dtype)):
        weak = old_weak
    return dtype, bool(weak)


def _default_dtype(dtype: np.dtype) -> np.dtype | None:
    """The dtype a Python number of `dtype`'s kind has (`_python_dtype`), None for bool and unsigned."""
    kind = _WEAK_SPEC.get(dtype.kind)
    return None if kind is None else _python_dtype(kind(0))


def weak_scalar(value: Any, dtype: np.dtype) -> Any:
    """A weakly typed device scalar of `dtype` holding `value` (a number or a 0-d array)."""
    if isinstance(value, (np.ndarray, np.generic, jax.Array)):
        value = value.item()
    return jnp.asarray(_WEAK_SPEC[dtype.kind](value))


def promoted_value(old: Any, value: Any) -> Any:
    """`value` for a parameter that holds `old`, with the type `promoted_type` gives: a weak
    scalar as a weak device scalar, a strong one as a read-only NumPy scalar, an array in its
    promoted dtype; a tracer is converted only where its dtype differs (under a trace a weak
    result of a strong tracer stays strong: JAX offers no public way to weaken one)."""
    if type(value) in _PY_SCALARS:  # the common case first: a Python number
        dtype, weak = promoted_type(parameter_type(old), value)
        if weak and dtype.kind in _WEAK_SPEC:
            return jnp.asarray(_WEAK_SPEC[dtype.kind](value))
        return _host_scalar(value, dtype)
    if not hasattr(value, "dtype"):
        value = np.asarray(value)  # a list or tuple of numbers: a strong array, as `jnp.asarray` makes it
    dtype, weak = promoted_type(parameter_type(old), value)
    if isinstance(value, jax.core.Tracer):
        return value if value.dtype == dtype else jnp.asarray(value, dtype=dtype)
    if isinstance(value, jax.Array) and value.dtype == dtype and value.weak_type == weak:
        return value
    scalar = np.shape(value) == ()
    if weak and scalar and dtype.kind in _WEAK_SPEC:
        return weak_scalar(value, dtype)
    if scalar and isinstance(value, (np.ndarray, np.generic)):
        return _host_scalar(value, dtype)
    return jnp.asarray(value, dtype=dtype)


def _host_scalar(value: Any, dtype: np.dtype) -> np.ndarray:
    """A read-only NumPy scalar (about 0.3 us to make; contexts are immutable, context.py)."""
    out = np.array(value, dtype=dtype)
    out.flags.writeable = False
    return out
