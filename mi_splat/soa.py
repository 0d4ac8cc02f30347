"""Plain struct-of-arrays containers shared by the pipeline stages.

Every stage of the renderer passes its data as a :class:`SoA`: a named set
of Dr.Jit arrays of equal length (one entry per image sample, per record,
...).  The helpers here gather, compress, concatenate and convert such sets
without knowing what they hold, so the stages stay free of bookkeeping.
"""

from __future__ import annotations

import drjit as dr
import numpy as np


class SoA:
    """A named set of Dr.Jit arrays that all have the same number of entries.

    Subclasses list their fields in ``FIELDS``; each field is a Dr.Jit array
    (``Float``, ``Point3f``, ``Matrix3f``, ...).  The class itself is
    variant-agnostic: field types are taken from the values it holds.
    """

    FIELDS: tuple = ()

    def __init__(self, **values):
        missing = set(self.FIELDS) - set(values)
        extra = set(values) - set(self.FIELDS)
        if missing or extra:
            raise TypeError(f'{type(self).__name__}: missing fields {sorted(missing)}, '
                            f'unknown fields {sorted(extra)}')
        for name in self.FIELDS:
            setattr(self, name, values[name])

    def items(self):
        return [(name, getattr(self, name)) for name in self.FIELDS]

    def __len__(self) -> int:
        return dr.width(getattr(self, self.FIELDS[0]))

    def eval(self):
        """Evaluate all fields in one kernel launch and return ``self``."""
        dr.eval(*[v for _, v in self.items()])
        return self

    def gather(self, index, active=True):
        """The entries ``index`` of every field, as a new set of the same type."""
        return type(self)(**{name: dr.gather(type(v), v, index, active)
                             for name, v in self.items()})

    def compress(self, mask):
        """The entries where ``mask`` is set (order kept)."""
        index = dr.compress(mask)
        return self.gather(index), index

    @classmethod
    def concat(cls, parts):
        """Concatenate sets of the same type entry-wise."""
        parts = nonempty(parts)
        if len(parts) <= 1:
            return parts[0] if parts else None
        # Join on the host.  A Dr.Jit concatenation bakes the parts' sizes
        # into its kernel (and a concatenation of n arrays is one kernel with
        # n inputs): a cache growing by a few records per frame would compile
        # new kernels every frame.  Records are few; the copy costs little.
        types = {name: type(v) for name, v in parts[0].items()}
        arrays = [p.to_numpy() for p in parts]
        return cls.from_numpy(types, {name: np.concatenate([a[name] for a in arrays])
                                      for name in cls.FIELDS})

    def to_numpy(self) -> dict:
        """Fields as NumPy arrays with the entry index first: ``(K,)``,
        ``(K, 3)`` for vectors and colours, ``(K, 3, 3)`` for matrices."""
        out = {}
        for name, v in self.items():
            a = to_numpy(v)
            if a.ndim == 2:  # (3, K) -> (K, 3)
                a = a.T
            elif a.ndim == 3:  # (3, 3, K) -> (K, 3, 3)
                a = np.moveaxis(a, -1, 0)
            out[name] = np.ascontiguousarray(a)
        return out

    @classmethod
    def from_numpy(cls, types: dict, arrays: dict):
        """Inverse of :meth:`to_numpy`; ``types`` maps field names to Dr.Jit types."""
        values = {}
        for name in cls.FIELDS:
            a = np.asarray(arrays[name], dtype=np.float32)
            if a.ndim == 2:
                a = a.T
            elif a.ndim == 3:
                a = np.moveaxis(a, 0, -1)
            values[name] = from_numpy(types[name], a)
        return cls(**values)


def to_numpy(v) -> np.ndarray:
    """A Dr.Jit array as NumPy, component by component for nested types
    (vector (3, K), matrix (3, 3, K)).  Each flat component is a plain copy;
    converting a nested array at once runs a kernel that interleaves the
    components with its length as a literal, compiled anew for every size."""
    if dr.depth_v(v) <= 1:
        return np.array(v)
    return np.stack([to_numpy(v[i]) for i in range(len(v))])


def from_numpy(kind, a: np.ndarray):
    """The inverse of :func:`to_numpy` for Dr.Jit type ``kind``, component by
    component (building a nested array from one NumPy array at once slices it
    with literal offsets, again a kernel per size)."""
    if dr.depth_v(kind) <= 1:
        return kind(np.ascontiguousarray(a))
    out = dr.zeros(kind, a.shape[-1])
    for i in range(a.shape[0]):
        out[i] = from_numpy(type(out[i]), a[i])
    return out


def nonempty(parts) -> list:
    """The parts that are neither ``None`` nor empty."""
    return [p for p in parts if p is not None and len(p) > 0]
