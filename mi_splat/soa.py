"""Plain struct-of-arrays containers shared by the pipeline stages.

Every stage of the renderer passes its data as a :class:`SoA`: a named set
of Dr.Jit arrays of equal length (one entry per image sample, per record,
...).  The helpers here gather, compress, concatenate and convert such sets
without knowing what they hold, so the stages stay free of bookkeeping.
"""

from __future__ import annotations

import drjit as dr
import numpy as np

from . import jit


class SoA:
    """A named set of Dr.Jit arrays with one entry per element.

    Subclasses list their fields in ``FIELDS`` and their Dr.Jit types in
    ``types()`` (``Float``, ``Point3f``, ``Matrix3f``, ...).  A field named
    in ``BLOCKS`` holds a fixed-size block of floats per element, flat
    (element-major; ``block_shape()`` gives the block's NumPy shape).
    ``META`` names plain values shared by all elements (e.g. an HSH order),
    given to the constructor with the fields and kept by every operation.
    A field may be ``None`` where nothing needs it (a G-buffer's camera
    rays): the operations pass it over.  A field in ``OPTIONAL`` (a dict of
    name to fill value) may be missing from :meth:`from_numpy`'s arrays
    (it is then ``None``); joined with sets that hold it, a set without it
    takes the fill value.
    """

    FIELDS: tuple = ()
    BLOCKS: tuple = ()
    META: tuple = ()
    OPTIONAL: dict = {}

    def __init__(self, **values):
        names = set(self.FIELDS) | set(self.META)
        missing, extra = names - set(values), set(values) - names
        if missing or extra:
            raise TypeError(f'{type(self).__name__}: missing fields {sorted(missing)}, '
                            f'unknown fields {sorted(extra)}')
        for name in self.META + self.FIELDS:
            setattr(self, name, values[name])

    @staticmethod
    def types() -> dict:
        raise NotImplementedError

    def block_shape(self) -> tuple:
        """NumPy shape of one element's block in the ``BLOCKS`` fields."""
        return ()

    def meta(self) -> dict:
        return {name: getattr(self, name) for name in self.META}

    def items(self):
        return [(name, getattr(self, name)) for name in self.FIELDS
                if getattr(self, name) is not None]

    def __len__(self) -> int:
        first = next(name for name in self.FIELDS if name not in self.BLOCKS)
        return dr.width(getattr(self, first))

    def eval(self):
        """Evaluate all fields in one kernel launch and return ``self``."""
        dr.eval(*[v for _, v in self.items()])
        return self

    def gather(self, index, active=True):
        """The elements ``index``, as a new set of the same type."""
        block = None
        if self.BLOCKS:
            size = int(np.prod(self.block_shape()))
            block = dr.repeat(index, size) * size + \
                dr.tile(dr.arange(type(index), size), dr.width(index))
        values = dict.fromkeys(self.FIELDS)
        values.update({name: dr.gather(type(v), v, block if name in self.BLOCKS else index, active)
                       for name, v in self.items()})
        return type(self)(**self.meta(), **values)

    @classmethod
    def concat(cls, parts):
        """Concatenate sets of the same type (and the same ``META``)."""
        parts = nonempty(parts)
        if len(parts) <= 1:
            return parts[0] if parts else None
        if any(p.meta() != parts[0].meta() for p in parts):
            raise ValueError(f'{cls.__name__}.concat: parts differ in '
                             f'{", ".join(cls.META)}')
        # Join on the host.  A Dr.Jit concatenation bakes the parts' sizes
        # into its kernel (and a concatenation of n arrays is one kernel with
        # n inputs): a cache growing by a few records per frame would compile
        # new kernels every frame.  Records are few; the copy costs little.
        arrays = [p.to_numpy() for p in parts]
        joined = {}
        for name in cls.FIELDS:
            if name in cls.OPTIONAL:
                if not any(name in a for a in arrays):
                    continue
                shape = parts[0].block_shape() if name in cls.BLOCKS else ()
                for p, a in zip(parts, arrays):
                    a.setdefault(name, np.full((len(p),) + shape, cls.OPTIONAL[name],
                                               np.float32))
            joined[name] = np.concatenate([a[name] for a in arrays])
        return cls.from_numpy({**arrays[0], **joined})

    def to_numpy(self) -> dict:
        """Fields as NumPy arrays with the element index first: ``(K,)``,
        ``(K, 3)`` for vectors and colours, ``(K, 3, 3)`` for matrices,
        ``(K, *block_shape())`` for blocks; ``META`` values as 0-d arrays."""
        out = {name: np.array(v) for name, v in self.meta().items()}
        for name, v in self.items():
            a = to_numpy(v)
            if name in self.BLOCKS:
                a = a.reshape((len(self),) + self.block_shape())
            elif a.ndim == 2:  # (3, K) -> (K, 3)
                a = a.T
            elif a.ndim == 3:  # (3, 3, K) -> (K, 3, 3)
                a = np.moveaxis(a, -1, 0)
            out[name] = np.ascontiguousarray(a)
        return out

    @classmethod
    def from_numpy(cls, arrays: dict):
        """Inverse of :meth:`to_numpy`."""
        types = cls.types()
        values = {name: arrays[name].item() for name in cls.META}
        for name in cls.FIELDS:
            if name in cls.OPTIONAL and name not in arrays:
                values[name] = None
                continue
            a = np.asarray(arrays[name], dtype=np.float32)
            if name in cls.BLOCKS:
                a = a.ravel()
            elif a.ndim == 2:
                a = a.T
            elif a.ndim == 3:
                a = np.moveaxis(a, 0, -1)
            values[name] = from_numpy(types[name], a)
        return cls(**values)

    @classmethod
    def empty(cls, **meta):
        """A set of no elements (and no optional fields)."""
        return cls(**meta, **{name: None if name in cls.OPTIONAL else dr.zeros(t, 0)
                              for name, t in cls.types().items()})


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
        return jit.host(kind, a)
    out = dr.zeros(kind, a.shape[-1])
    for i in range(a.shape[0]):
        out[i] = from_numpy(type(out[i]), a[i])
    return out


def nonempty(parts) -> list:
    """The parts that are neither ``None`` nor empty."""
    return [p for p in parts if p is not None and len(p) > 0]
