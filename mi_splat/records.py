"""Irradiance records and the cache that owns them.

A record (paper, Section 3) is ``{p_k, n_k, E_k, R_k, grad_r, grad_t}``:

========  ===========  ==========================================================
field     type         meaning
========  ===========  ==========================================================
``p``     Point3f      record position p_k
``n``     Vector3f     shading normal n_k (facing the side the record was seen from)
``E``     Color3f      first-bounce indirect irradiance E_k (W/m^2, RGB)
``R``     Float        harmonic-mean distance R_k, clamped in screen space
``grad_r`` Matrix3f    rotational gradient; row c is the gradient of channel c
``grad_t`` Matrix3f    translational gradient; row c is the gradient of channel c
========  ===========  ==========================================================

Gradients are stored in absolute units (Ward and Heckbert 1992), so the
extrapolation of Eq. (8) reads ``E'_k = E_k + grad_r (n_k x n) + grad_t (p - p_k)``;
the paper's ``E_k (1 + ...)`` form uses the same gradients divided by ``E_k``.
Records know nothing about cameras: they are reused from any viewpoint.
"""

from __future__ import annotations

import os

import drjit as dr
import mitsuba as mi
import numpy as np

from .soa import SoA, from_numpy, nonempty, to_numpy


class RecordSet(SoA):
    """Struct of arrays of irradiance records (see the module docstring)."""

    FIELDS = ('p', 'n', 'E', 'R', 'grad_r', 'grad_t')

    @staticmethod
    def types():
        return {'p': mi.Point3f, 'n': mi.Vector3f, 'E': mi.Color3f, 'R': mi.Float,
                'grad_r': mi.Matrix3f, 'grad_t': mi.Matrix3f}

    @classmethod
    def from_arrays(cls, arrays):
        """Records from NumPy arrays shaped as :meth:`to_numpy` returns them."""
        return cls.from_numpy(cls.types(), arrays)


class _Cache:
    """Records of one kind, persistent across renders (Algorithm 2 reuses
    them from frame to frame); ``records`` is a record set or ``None``."""

    KIND = None     # the record set class

    def __init__(self, records=None):
        self.records = records if records is not None and len(records) > 0 else None

    def __len__(self) -> int:
        return 0 if self.records is None else len(self.records)

    def append(self, new):
        """Add records (evaluated once, so later kernels only read them)."""
        if new is None or len(new) == 0:
            return
        self.records = self.KIND.concat([self.records, new]).eval()

    def clear(self):
        self.records = None

    def save(self, path: str | os.PathLike):
        """Write the records to a NumPy ``.npz`` file."""
        np.savez(path, **self.to_numpy())

    @classmethod
    def load(cls, path: str | os.PathLike):
        """Read records written by :meth:`save` (for the current variant)."""
        with np.load(path) as f:
            arrays = {k: f[k] for k in f.files}
        if arrays['R'].shape[0] == 0:
            return cls()
        return cls.from_numpy(arrays)


class RecordCache(_Cache):
    """The irradiance records of one scene (a :class:`RecordSet`)."""

    KIND = RecordSet

    def __repr__(self) -> str:
        return f'RecordCache[{len(self)} records]'

    def to_numpy(self) -> dict:
        """Records as NumPy arrays: ``p``, ``n``, ``E`` (K, 3), ``R`` (K,),
        ``grad_r``, ``grad_t`` (K, 3, 3), gradient rows per colour channel."""
        if self.records is None:
            shapes = {'p': (0, 3), 'n': (0, 3), 'E': (0, 3), 'R': (0,),
                      'grad_r': (0, 3, 3), 'grad_t': (0, 3, 3)}
            return {k: np.zeros(s, np.float32) for k, s in shapes.items()}
        return self.records.to_numpy()

    @classmethod
    def from_numpy(cls, arrays: dict) -> 'RecordCache':
        """Build a cache from arrays shaped as :meth:`to_numpy` returns them."""
        return cls(RecordSet.from_arrays(arrays))


class RadianceRecordSet:
    """Radiance records (Krivanek et al. 2005) at glossy surfaces.

    Per record: position ``p``, normal ``n`` (its local frame is
    ``mi.Frame3f(n)``), harmonic-mean distance ``R``, and for each of the
    ``order^2`` HSH coefficients of the incoming radiance (RGB) its value and
    its translational gradient along the frame's two tangent axes (record-
    local, like the Ward-Heckbert gradient it generalises).  Coefficients are
    flat Float arrays indexed ``(record * order^2 + i) * 3 + channel``:
    ``L``, ``grad_s``, ``grad_t``.
    """

    FIELDS = ('p', 'n', 'R', 'L', 'grad_s', 'grad_t')

    def __init__(self, order, p, n, R, L, grad_s, grad_t):
        self.order = int(order)
        self.p, self.n, self.R, self.L, self.grad_s, self.grad_t = p, n, R, L, grad_s, grad_t

    def __len__(self):
        return dr.width(self.R)

    def eval(self):
        dr.eval(self.p, self.n, self.R, self.L, self.grad_s, self.grad_t)
        return self

    def to_numpy(self) -> dict:
        K, n2 = len(self), self.order * self.order
        return {'order': np.array(self.order),
                'p': to_numpy(self.p).T.copy(), 'n': to_numpy(self.n).T.copy(),
                'R': np.array(self.R),
                'L': np.array(self.L).reshape(K, n2, 3),
                'grad_s': np.array(self.grad_s).reshape(K, n2, 3),
                'grad_t': np.array(self.grad_t).reshape(K, n2, 3)}

    @classmethod
    def from_numpy(cls, a: dict) -> 'RadianceRecordSet':
        f = lambda v: np.ascontiguousarray(np.asarray(v, np.float32))  # noqa: E731
        return cls(int(a['order']), from_numpy(mi.Point3f, f(a['p']).T),
                   from_numpy(mi.Vector3f, f(a['n']).T),
                   mi.Float(f(a['R'])), mi.Float(f(a['L']).ravel()),
                   mi.Float(f(a['grad_s']).ravel()), mi.Float(f(a['grad_t']).ravel()))

    @classmethod
    def concat(cls, parts):
        parts = nonempty(parts)
        if len(parts) <= 1:
            return parts[0] if parts else None
        arrays = [p.to_numpy() for p in parts]
        if len({int(a['order']) for a in arrays}) != 1:
            raise ValueError('RadianceRecordSet.concat: records of different HSH orders')
        out = {k: np.concatenate([a[k] for a in arrays]) for k in cls.FIELDS}
        out['order'] = arrays[0]['order']
        return cls.from_numpy(out)


class RadianceCache(_Cache):
    """The radiance records of one scene (a :class:`RadianceRecordSet`)."""

    KIND = RadianceRecordSet

    def __repr__(self) -> str:
        return f'RadianceCache[{len(self)} records, order {self.order}]'

    @property
    def order(self) -> int:
        return 0 if self.records is None else self.records.order

    @classmethod
    def from_numpy(cls, arrays: dict) -> 'RadianceCache':
        """Build a cache from arrays shaped as :meth:`to_numpy` returns them."""
        return cls(RadianceRecordSet.from_numpy(arrays))

    def to_numpy(self) -> dict:
        if self.records is None:
            return {'order': np.array(0), 'p': np.zeros((0, 3), np.float32),
                    'n': np.zeros((0, 3), np.float32), 'R': np.zeros(0, np.float32),
                    'L': np.zeros((0, 0, 3), np.float32),
                    'grad_s': np.zeros((0, 0, 3), np.float32),
                    'grad_t': np.zeros((0, 0, 3), np.float32)}
        return self.records.to_numpy()
