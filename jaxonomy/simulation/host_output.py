"""A host program's results as one float64 array.

Each output array of a compiled call costs the caller time on CPU (an output
buffer, a `jax.Array`, a read back): a host chunk that returned its packed
carry, recording buffers and final states as five arrays spent a sixth of a
bouncing-ball run on that alone (bench/README.md, "Host path"). `Flat64` lays arrays of fixed
shapes and dtypes end to end in one float64 vector, losslessly, so a call
returns one array and the host reads views of it:

- float64 is stored as is; other floats, booleans and integers of up to 32 bits
  are converted (float64 holds each of their values exactly);
- 64-bit integers are split into a high and a low 32-bit half, each converted
  (a bit cast would put small integers in float64's subnormal range, which a
  CPU running with denormals flushed to zero may read back as 0);
- complex numbers are stored as real and imaginary parts.

`encode` and `decode` run inside `jit`; `read` runs on NumPy arrays on the
host. `HostOutput` says where a host program's packed carry,
recording buffers and final states lie in its array.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..framework.state import LeafState

__all__ = ["Flat64", "HostOutput"]

_FIELDS = ("continuous_state", "discrete_state", "mode", "cache")

_LOW = 0xFFFFFFFF


def _kind(dtype: np.dtype) -> str:
    if dtype == np.float64:
        return "same"
    if dtype.kind == "b" or (dtype.kind in "iu" and dtype.itemsize <= 4) or (dtype.kind == "f" and dtype.itemsize < 8):
        return "exact"
    if dtype.kind in "iu" and dtype.itemsize == 8:
        return "split"
    if dtype.kind == "c":
        return "complex"
    raise TypeError(f"a simulation state or recorded signal of dtype {dtype} cannot be returned to the host; "
                    "use a boolean, integer, float or complex dtype")


class Flat64:
    """The layout of a list of arrays (static shapes and dtypes) in one float64 vector."""

    def __init__(self, templates):
        self.slots = []  # per array: (start, size, shape, dtype, kind)
        start = 0
        for a in templates:
            dtype, shape = np.dtype(a.dtype), tuple(a.shape)
            n, kind = int(np.prod(shape)), _kind(dtype)
            self.slots.append((start, n, shape, dtype, kind))
            start += 2 * n if kind in ("split", "complex") else n
        self.size = start

    # -- inside jit ---------------------------------------------------------------
    def encode(self, arrays) -> jax.Array:
        parts = []
        for a, (_, _, _, dtype, kind) in zip(arrays, self.slots):
            flat = jnp.ravel(a)
            if kind == "same":
                parts.append(flat)
            elif kind == "exact":
                parts.append(flat.astype(jnp.float64))
            elif kind == "split":
                v = flat if dtype.kind == "i" else jax.lax.bitcast_convert_type(flat, jnp.int64)
                parts += [(v >> 32).astype(jnp.float64), (v & _LOW).astype(jnp.float64)]
            else:
                parts += [jnp.real(flat).astype(jnp.float64), jnp.imag(flat).astype(jnp.float64)]
        return jnp.concatenate(parts) if parts else jnp.zeros((0,), jnp.float64)

    def decode(self, vec, count: int | None = None) -> list:
        """The first `count` arrays (all by default) from the vector."""
        out = []
        for start, n, shape, dtype, kind in self.slots[:count]:
            if kind == "split":
                v = (vec[start:start + n].astype(jnp.int64) << 32) | vec[start + n:start + 2 * n].astype(jnp.int64)
                a = v if dtype.kind == "i" else jax.lax.bitcast_convert_type(v, dtype)
            elif kind == "complex":
                a = jax.lax.complex(vec[start:start + n], vec[start + n:start + 2 * n]).astype(dtype)
            else:
                a = vec[start:start + n].astype(dtype)
            out.append(a.reshape(shape))
        return out

    # -- on the host --------------------------------------------------------------
    def read(self, host: np.ndarray, k: int, rows: int | None = None) -> np.ndarray:
        """Array `k` from the host copy of the vector; only its first `rows` rows
        when given. A float64 array is a view, the others are converted copies."""
        start, n, shape, dtype, kind = self.slots[k]
        if rows is not None:
            per_row = n // shape[0] if shape[0] else 0
            shape, n = (rows,) + shape[1:], rows * per_row
        if kind == "same":
            return host[start:start + n].reshape(shape)
        if kind == "exact":
            return host[start:start + n].astype(dtype).reshape(shape)
        full = self.slots[k][1]  # the halves lie a whole array apart
        a, b = host[start:start + n], host[start + full:start + full + n]
        if kind == "split":
            return ((a.astype(np.int64) << 32) | b.astype(np.int64)).view(dtype).reshape(shape)
        return (a + 1j * b).astype(dtype).reshape(shape)


class HostOutput:
    """A host program's output array: a header (the status and the number of
    recorded rows, as float64), the carry's `CarryPack` groups, the recording
    buffers (time, then each signal), then the leaves of the final states.
    The host reads it after every chunk, so the reads are set up once here."""

    def __init__(self, pack, arrays, n_buffers: int, final_states: tuple):
        """`arrays`: the pack groups, buffers and final-state leaves (traced);
        `final_states`: the final states themselves (a tuple of `LeafState`)."""
        self.pack = pack
        self.layout = Flat64([np.zeros(2)] + list(arrays))
        self.n_packs = len(pack.dtypes)
        self.n_buffers = n_buffers
        first = 1 + self.n_packs
        self._buffers = [self._rows_reader(k) for k in range(first, first + n_buffers)]
        self._final = [self._whole_reader(k) for k in range(first + n_buffers, len(self.layout.slots))]
        self._states = [(s.name, [self._field(getattr(s, f)) for f in _FIELDS]) for s in final_states]

    def encode(self, carry, arrays) -> jax.Array:
        header = jnp.stack([carry.status, carry.idx]).astype(jnp.float64)
        return self.layout.encode([header] + list(arrays))

    def decode_packs(self, vec) -> list:
        return self.layout.decode(vec, 1 + self.n_packs)[1:]

    def _rows_reader(self, k):
        start, n, shape, _, kind = self.layout.slots[k]
        if kind != "same":
            return lambda host, rows: self.layout.read(host, k, rows)
        width = n // shape[0] if shape[0] else 0
        if len(shape) == 1:
            return lambda host, rows: host[start:start + rows]
        tail = shape[1:]
        return lambda host, rows: host[start:start + rows * width].reshape((rows,) + tail)

    def _whole_reader(self, k):
        start, n, shape, _, kind = self.layout.slots[k]
        if kind != "same":
            return lambda host: self.layout.read(host, k)
        if shape == (n,):
            return lambda host: host[start:start + n]
        return lambda host: host[start:start + n].reshape(shape)

    @staticmethod
    def status(host: np.ndarray) -> int:
        return int(host[0])

    @staticmethod
    def rows(host: np.ndarray) -> int:
        """Recorded rows in the chunk."""
        return int(host[1])

    def packs(self, host: np.ndarray) -> tuple:
        """The carry's pack groups on the host (for `CarryPack.field` and `unpack`)."""
        return tuple(self.layout.read(host, g) for g in range(1, 1 + self.n_packs))

    def buffers(self, host: np.ndarray, rows: int) -> tuple:
        """(times, [signal rows]): the first `rows` recorded rows."""
        read = self._buffers
        return read[0](host, rows), [r(host, rows) for r in read[1:]]

    @staticmethod
    def _field(value):
        """How a state field is rebuilt from its leaves: (leaf count, treedef or None
        for a bare array, the value itself when it has no leaves)."""
        leaves, treedef = jax.tree_util.tree_flatten(value)
        if not leaves:
            return 0, None, value
        return len(leaves), None if treedef.num_nodes == 1 else treedef, None

    def final_states(self, host: np.ndarray) -> tuple:
        """The states at the chunk's end, as NumPy arrays (built without
        `tree_unflatten`, which is slow per `LeafState`)."""
        leaves = [r(host) for r in self._final]
        states, at = [], 0
        for name, fields in self._states:
            values = []
            for n, treedef, constant in fields:
                if n == 0:
                    values.append(constant)
                elif treedef is None:
                    values.append(leaves[at])
                else:
                    values.append(treedef.unflatten(leaves[at:at + n]))
                at += n
            states.append(LeafState.trusted(name, *values))
        return tuple(states)
