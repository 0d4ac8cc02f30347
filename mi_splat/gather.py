"""Gathering records at arbitrary points: the second way to serve a kind of
record, next to splatting.

Splatting serves the points the camera sees.  Points reached otherwise (the
far end of a mirror or a pane of glass along a camera path) are not in the
image, so no splat reaches them; they *gather*: a spatial lookup finds the
records whose sphere of influence (radius a R_k, Eq. 4) contains the point,
and Eqs. (1)-(3) and (8) are evaluated there, exactly as the splat does.

The lookup is a hashed grid with one level per power of two of the radius
(:class:`RecordGrid`): a record of radius r goes to the level whose cells
are at least 2 r wide, into the (at most 2 x 2 x 2) cells its sphere's
bounding box touches, so that a point finds every record that can reach it
in the one cell of each level that contains it.  Buckets are filled by a
counting sort (``dr.scatter_inc``); each entry keeps its cell, so that hash
collisions are told apart.  Everything is Dr.Jit: one kernel to build, one
symbolic loop per level to query.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import drjit as dr
import mitsuba as mi
import numpy as np

from . import jit
from .records import RecordSet
from .splat import Weighting, contributes, extrapolate, record_weight, sector_test

EMPTY = 0xFFFFFFFF
LEVELS = 16         # grid levels, cell sizes h0 to h0 2^15 (records of larger radii share the top)


@dataclass
class RecordGrid:
    """The hashed multi-level grid of one record set (see the module
    docstring): cell size ``h0 * 2^level``; ``start`` (T + 1 entries) the
    bucket offsets into ``entry`` (record indices) and ``cell`` (the
    entries' level and cell, packed in three UInt32s and a level)."""
    h0: float
    levels: int         # levels in use (queries scan LEVELS, the same kernel for any cache)
    table: int
    start: mi.UInt32
    entry: mi.UInt32
    ix: mi.Int32
    iy: mi.Int32
    iz: mi.Int32
    level: mi.UInt32

    @staticmethod
    def build(records: RecordSet, accuracy: float) -> 'RecordGrid | None':
        K = len(records) if records is not None else 0
        if K == 0:
            return None
        r = np.array(accuracy * records.R, np.float64)
        r = np.where(np.isfinite(r) & (r > 0), r, np.nan)
        if not np.any(np.isfinite(r)):
            return None
        # (radii spanning more than LEVELS octaves: the smallest share cells
        # larger than they need, so that the largest fit the top level)
        h0 = max(2.0 * float(np.nanmin(r)), 2.0 * float(np.nanmax(r)) / 2.0 ** (LEVELS - 1))
        lvl = np.ceil(np.log2(np.maximum(2.0 * r / h0, 1.0)) - 1e-9)
        lvl = np.minimum(np.where(np.isfinite(lvl), lvl, 0), LEVELS - 1).astype(np.uint32)
        levels = int(lvl.max()) + 1
        table = 1 << max(4, int(math.ceil(math.log2(8 * K))))

        # (record, corner) lanes: the cells of its level its bounding box touches
        lane = dr.arange(mi.UInt32, 8 * K)
        rec = lane // 8
        corner = lane - rec * 8
        level = dr.gather(mi.UInt32, jit.host(mi.UInt32, lvl), rec)
        # (h0 follows the records: a kernel input, else every render's
        # records made this kernel, and the gathers', new ones)
        h = jit.one(mi.Float, h0) * dr.power(2.0, mi.Float(level))
        p = dr.gather(mi.Point3f, records.p, rec)
        rr = dr.gather(mi.Float, jit.host(mi.Float, np.nan_to_num(r, nan=-1.0).astype(np.float32)), rec)
        ok = rr > 0
        cells = []
        for a in range(3):
            lo = mi.Int32(dr.floor((p[a] - rr) / h))
            hi = mi.Int32(dr.floor((p[a] + rr) / h))
            bit = mi.Int32((corner >> a) & 1)
            ok &= lo + bit <= hi
            cells.append(lo + bit)
        key = _hash(level, *cells, table)

        count = dr.zeros(mi.UInt32, table)
        slot = dr.scatter_inc(count, key, ok)
        dr.eval(count, slot)
        start = np.zeros(table + 1, np.uint32)
        start[1:] = np.cumsum(np.array(count), dtype=np.uint64).astype(np.uint32)
        start = jit.host(mi.UInt32, start)
        index = dr.gather(mi.UInt32, start, key, ok) + slot
        n = int(start[table])
        out = [dr.full(mi.UInt32, EMPTY, n), dr.zeros(mi.Int32, n), dr.zeros(mi.Int32, n),
               dr.zeros(mi.Int32, n), dr.zeros(mi.UInt32, n)]
        for arr, value in zip(out, (rec, *cells, level)):
            dr.scatter(arr, value, index, ok)
        dr.eval(*out)
        return RecordGrid(h0, levels, table, start, *out)


def lookup(records: RecordSet | None, weighting: Weighting):
    """What a gather needs of a record set: ``(records, RecordGrid,
    Weighting)``, or None where there is no record to gather."""
    grid = RecordGrid.build(records, weighting.accuracy)
    return None if grid is None else (records, grid, weighting)


def _hash(level, x, y, z, table: int):
    h = mi.UInt32(x) * 73856093 ^ mi.UInt32(y) * 19349663 ^ mi.UInt32(z) * 83492791 \
        ^ mi.UInt32(level) * 2654435761
    # (the table size is opaque: a growing cache reuses the compiled kernels)
    return h & dr.opaque(mi.UInt32, table - 1)


def _buckets(grid: RecordGrid, p: mi.Point3f, active):
    """Per level: the level, the cell of ``p`` there and its bucket's entry
    range (lo, hi)."""
    h0 = dr.opaque(mi.Float, grid.h0)
    for level in range(LEVELS):
        h = h0 * 2.0 ** level
        cell = [mi.Int32(dr.floor(p[a] / h)) for a in range(3)]
        key = _hash(mi.UInt32(level), *cell, grid.table)
        yield (level, cell, dr.gather(mi.UInt32, grid.start, key, active),
               dr.gather(mi.UInt32, grid.start, key + 1, active))


def _entry(table, i, level, cell):
    """Whether bucket entry ``i`` is of this level and cell (not a hash
    collision), and its record."""
    entry, ix, iy, iz, lvl = table
    ok = (dr.gather(mi.UInt32, lvl, i) == level) & (dr.gather(mi.Int32, ix, i) == cell[0]) \
        & (dr.gather(mi.Int32, iy, i) == cell[1]) & (dr.gather(mi.Int32, iz, i) == cell[2])
    return ok, dr.gather(mi.UInt32, entry, i, ok)


def gather(records: RecordSet, grid: RecordGrid | None, weighting: Weighting,
           p: mi.Point3f, n: mi.Vector3f, active=True):
    """Eq. (1) at points ``p`` with normals ``n``: the weighted sum of the
    records' extrapolated irradiance (Eq. 8) over those that pass Eq. (3),
    and the sum of their weights (accumulated as ``weighting`` says).
    Returns ``(E, w)``: ``E`` normalised, zero where no record reaches."""
    width = dr.width(p)
    sum_E, sum_w = mi.Color3f(0.0), dr.zeros(mi.Float, width)
    if grid is None:
        return sum_E, sum_w
    active = mi.Bool(active)
    table = (grid.entry, grid.ix, grid.iy, grid.iz, grid.level)
    for level, cell, lo, hi in _buckets(grid, p, active):
        sum_E, sum_w = _scan(records, table, weighting.accuracy, weighting.accumulated,
                             weighting.normal_weight, p, n, active, level, cell, lo, hi,
                             sum_E, sum_w)
    inv = dr.select(sum_w > 0, dr.rcp(sum_w), 0.0)
    return sum_E * inv, sum_w


@dr.syntax
def _scan(records, table, accuracy, accumulate, kappa, p, n, active, level, cell, lo, hi,
          sum_E, sum_w):
    """The entries lo..hi of one bucket, for each lane: those of this level
    and cell whose record passes Eq. (3) at the lane's point add to the sums.
    (The grid's arrays come as a tuple: a dataclass would be loop state.)"""
    i = mi.UInt32(lo)
    while active & (i < hi):
        ok, k = _entry(table, i, level, cell)
        pk = dr.gather(mi.Point3f, records.p, k, ok)
        nk = dr.gather(mi.Vector3f, records.n, k, ok)
        Rk = dr.gather(mi.Float, records.R, k, ok)
        w = record_weight(p, n, pk, nk, Rk, kappa)                       # Eq. (2)
        ok &= contributes(w, p, n, pk, nk, Rk, accuracy)                 # Eq. (3)
        ok &= sector_test(records.near, nk)(p, pk, k, ok)               # (sector_bound)
        E = extrapolate(dr.gather(mi.Color3f, records.E, k, ok),          # Eq. (8)
                        dr.gather(mi.Matrix3f, records.grad_r, k, ok),
                        dr.gather(mi.Matrix3f, records.grad_t, k, ok), p, n, pk, nk)
        wa = accumulate(w)
        sum_E += dr.select(ok, wa * E, 0.0)
        sum_w += dr.select(ok, wa, 0.0)
        i += 1
    return sum_E, sum_w
