"""Irradiance records and the cache that owns them.

A record (paper, Section 3) is ``{p_k, n_k, E_k, R_k, grad_r, grad_t}``:

========  ===========  ==========================================================
field     type         meaning
========  ===========  ==========================================================
``p``     Point3f      record position p_k
``n``     Vector3f     shading normal n_k (facing the side the record was seen from)
``E``     Color3f      first-bounce indirect irradiance E_k (W/m^2, RGB)
``R``     Float        radius R_k (Hessian length), clamped in screen space
``grad_r`` Matrix3f    rotational gradient; row c is the gradient of channel c
``grad_t`` Matrix3f    translational gradient; row c is the gradient of channel c
``near``  SECTORS x    optional (``sector_bound``): the reach toward each of
          Float        ``SECTORS`` azimuth sectors of the tangent plane of
                       ``mi.Frame3f(n)`` (sector i spans azimuths
                       [2 pi i, 2 pi (i + 1)) / SECTORS from ``s`` towards ``t``);
                       ``inf`` where the record's grazing rays met nothing
========  ===========  ==========================================================

Gradients are stored in absolute units (Ward and Heckbert 1992), so the
extrapolation of Eq. (8) reads ``E'_k = E_k + grad_r (n_k x n) + grad_t (p - p_k)``;
the paper's ``E_k (1 + ...)`` form uses the same gradients divided by ``E_k``.
Records know nothing about cameras: they are reused from any viewpoint.
"""

from __future__ import annotations

import os
import zipfile

import mitsuba as mi
import numpy as np

from .soa import SoA

# Azimuth sectors of an irradiance record's directional reach (``near``)
SECTORS = 32


class RecordSet(SoA):
    """Struct of arrays of irradiance records (see the module docstring)."""

    FIELDS = ('p', 'n', 'E', 'R', 'grad_r', 'grad_t', 'near')
    BLOCKS = ('near',)
    OPTIONAL = {'near': np.inf}

    @staticmethod
    def types():
        return {'p': mi.Point3f, 'n': mi.Vector3f, 'E': mi.Color3f, 'R': mi.Float,
                'grad_r': mi.Matrix3f, 'grad_t': mi.Matrix3f, 'near': mi.Float}

    def block_shape(self):
        return (SECTORS,)


class RadianceRecordSet(SoA):
    """Radiance records (Krivanek et al. 2005) at glossy surfaces.

    Per record: position ``p``, normal ``n`` (its local frame is
    ``mi.Frame3f(n)``), harmonic-mean distance ``R``, and for each of the
    ``order^2`` HSH coefficients of the incoming radiance (RGB) its value and
    its translational gradient along the frame's two tangent axes (record-
    local, like the Ward-Heckbert gradient it generalises).  The coefficient
    fields ``L``, ``grad_s``, ``grad_t`` are blocks of ``order^2 x 3`` floats
    per record, indexed ``(record * order^2 + i) * 3 + channel``.
    """

    FIELDS = ('p', 'n', 'R', 'L', 'grad_s', 'grad_t')
    BLOCKS = ('L', 'grad_s', 'grad_t')
    META = ('order',)

    @staticmethod
    def types():
        return {'p': mi.Point3f, 'n': mi.Vector3f, 'R': mi.Float,
                'L': mi.Float, 'grad_s': mi.Float, 'grad_t': mi.Float}

    def block_shape(self):
        return (self.order * self.order, 3)


class RecordCache:
    """Records of one kind, persistent across renders (Algorithm 2 reuses
    them from frame to frame): ``records`` (a record set of ``RECORDS``'s
    type, or ``None``) and the ``accuracy`` their radii were clamped for
    (``None`` until the first records arrive).  Irradiance records by
    default; :class:`RadianceCache` holds radiance records."""

    RECORDS = RecordSet

    def __init__(self, records=None, accuracy: float | None = None):
        self.records = records if records is not None and len(records) > 0 else None
        self.accuracy = accuracy

    def __len__(self) -> int:
        return 0 if self.records is None else len(self.records)

    def __repr__(self) -> str:
        return f'{type(self).__name__}[{len(self)} records, accuracy {self.accuracy}]'

    def append(self, new, accuracy: float):
        """Add records made for ``accuracy`` (evaluated once, so later
        kernels only read them)."""
        if new is None or len(new) == 0:
            return
        if self.accuracy is not None and len(self) and self.accuracy != accuracy:
            raise ValueError(f'{type(self).__name__}: records for accuracy {accuracy} '
                             f'cannot join records made for {self.accuracy}')
        self.accuracy = accuracy
        self.records = self.RECORDS.concat([self.records, new]).eval()

    def clear(self):
        self.records = None

    def to_numpy(self) -> dict:
        """The records as NumPy arrays (see the record set's ``to_numpy``);
        irradiance records: ``p``, ``n``, ``E`` (K, 3), ``R`` (K,),
        ``grad_r``, ``grad_t`` (K, 3, 3), gradient rows per colour channel."""
        if self.records is None:
            return self.RECORDS.empty(**{m: 0 for m in self.RECORDS.META}).to_numpy()
        return self.records.to_numpy()

    @classmethod
    def from_numpy(cls, arrays: dict, accuracy: float | None = None):
        """A cache from arrays shaped as :meth:`to_numpy` returns them."""
        if arrays['R'].shape[0] == 0:
            return cls(accuracy=accuracy)
        return cls(cls.RECORDS.from_numpy(arrays), accuracy)

    def save(self, path: str | os.PathLike):
        """Write the records and their accuracy to a NumPy ``.npz`` file."""
        np.savez(path, **self.to_numpy(), accuracy=np.nan if self.accuracy is None
                 else self.accuracy)

    @classmethod
    def load(cls, path: str | os.PathLike):
        """Read records written by :meth:`save` (for the current variant).
        A file that is not such a cache (another file type, missing or
        misshapen arrays, non-finite values) raises ``ValueError`` saying
        what is wrong."""
        try:
            f = np.load(path, allow_pickle=False)
            if not isinstance(f, np.lib.npyio.NpzFile):
                raise ValueError('a single array, not an .npz archive of records')
            with f:
                arrays = {k: f[k] for k in f.files}
        except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as e:
            raise ValueError(f'{cls.__name__}.load({str(path)!r}): not a record cache '
                             f'written by save(): {e}') from None
        accuracy = float(arrays.pop('accuracy', np.nan))
        cls._check(arrays, path)
        return cls.from_numpy(arrays, None if np.isnan(accuracy) else accuracy)

    @classmethod
    def _check(cls, arrays: dict, path):
        who = f'{cls.__name__}.load({str(path)!r})'
        optional = cls.RECORDS.OPTIONAL
        missing = [k for k in cls.RECORDS.FIELDS + cls.RECORDS.META
                   if k not in arrays and k not in optional]
        if missing:
            raise ValueError(f'{who}: missing arrays {missing} (found {sorted(arrays)})')
        meta = {k: arrays[k].item() for k in cls.RECORDS.META}
        empty_set = cls.RECORDS.empty(**meta)
        empty = empty_set.to_numpy()
        K = arrays['R'].shape[0] if arrays['R'].ndim == 1 else -1
        for k in cls.RECORDS.FIELDS:
            if k not in arrays:
                continue
            want = (K,) + (empty_set.block_shape() if k in optional else empty[k].shape[1:])
            if arrays[k].shape != want:
                raise ValueError(f'{who}: array {k!r} has shape {arrays[k].shape}, '
                                 f'expected {want}')
            # R and the optional reaches may be infinite, never NaN or <= 0
            if k == 'R' or k in optional:
                if K and not np.all(arrays[k] > 0):
                    raise ValueError(f'{who}: array {k!r} has values that are not positive')
            elif not np.all(np.isfinite(arrays[k])):
                raise ValueError(f'{who}: array {k!r} has non-finite values')


class RadianceCache(RecordCache):
    """The radiance records of one scene (a :class:`RadianceRecordSet`)."""

    RECORDS = RadianceRecordSet

    @property
    def order(self) -> int:
        return 0 if self.records is None else self.records.order
