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

import mitsuba as mi
import numpy as np

from .soa import SoA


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


class RecordCache:
    """The records of one scene, persistent across renders (Algorithm 2 reuses
    them from frame to frame).

    ``records`` is a :class:`RecordSet` (or ``None`` when empty).
    """

    def __init__(self, records: RecordSet | None = None):
        self.records = records if records is not None and len(records) > 0 else None

    def __len__(self) -> int:
        return 0 if self.records is None else len(self.records)

    def __repr__(self) -> str:
        return f'RecordCache[{len(self)} records]'

    def append(self, new: RecordSet | None):
        """Add records (evaluated once, so later kernels only read them)."""
        if new is None or len(new) == 0:
            return
        self.records = RecordSet.concat([self.records, new]).eval()

    def clear(self):
        self.records = None

    def to_numpy(self) -> dict:
        """Records as NumPy arrays: ``p``, ``n``, ``E`` (K, 3), ``R`` (K,),
        ``grad_r``, ``grad_t`` (K, 3, 3), gradient rows per colour channel."""
        if self.records is None:
            shapes = {'p': (0, 3), 'n': (0, 3), 'E': (0, 3), 'R': (0,),
                      'grad_r': (0, 3, 3), 'grad_t': (0, 3, 3)}
            return {k: np.zeros(s, np.float32) for k, s in shapes.items()}
        return self.records.to_numpy()

    def save(self, path: str | os.PathLike):
        """Write the records to a NumPy ``.npz`` file."""
        np.savez(path, **self.to_numpy())

    @classmethod
    def load(cls, path: str | os.PathLike) -> 'RecordCache':
        """Read records written by :meth:`save` (for the current variant)."""
        with np.load(path) as f:
            arrays = {k: f[k] for k in RecordSet.FIELDS}
        if arrays['R'].shape[0] == 0:
            return cls()
        return cls.from_numpy(arrays)

    @classmethod
    def from_numpy(cls, arrays: dict) -> 'RecordCache':
        """Build a cache from arrays shaped as :meth:`to_numpy` returns them."""
        return cls(RecordSet.from_arrays(arrays))
