"""Step 3 of Algorithm 2: place new records where the splat buffer's weight
is too low (Eq. 10), compute them and splat them.

The paper scans the pixels one by one, computing and splatting a record at
each uncovered one before moving on.  :func:`place_parallel` does the same
work in passes: each pass picks a set of uncovered samples that are at least
``c`` pixels apart (one per grid cell of size ``c``, then a one-round Luby
test against the eight neighbouring cells), computes all their records in
one hemisphere wavefront, splats them, and shrinks ``c``.  It stops when
every valid sample is covered, or at a bound on records or passes.

:func:`place_sequential` is the paper's scan, kept as the reference for
tests (small images only: it launches kernels per record).
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass
from typing import Callable

import drjit as dr
import mitsuba as mi
import numpy as np

from .gbuffer import GBuffer, SampleGrid
from .hemisphere import RecordPoints
from .records import RecordSet
from .splat import SplatBuffer

SHRINK = 0.7            # cell size factor from one pass to the next
PRIORITY_MUL = 2654435761  # odd: idx * PRIORITY_MUL mod 2^32 is a permutation
SEQUENTIAL_MAX_SAMPLES = 1 << 18


@dataclass
class PlacementResult:
    records: RecordSet | None   # the new records (already splatted)
    passes: int
    uncovered: int              # valid samples still uncovered at the end
    rays: int


def _points(gb: GBuffer, index) -> RecordPoints:
    sub = gb.gather(index)
    return RecordPoints(sub.p, sub.n, sub.ng, sub.footprint)


def place_parallel(gb: GBuffer, grid: SampleGrid, buffer: SplatBuffer,
                   compute: Callable, splat_new: Callable, start_cell: float,
                   max_new: int, max_passes: int, timer=None) -> PlacementResult:
    """Passes of (pick well-separated uncovered samples, compute, splat).

    ``compute(points, pass_index) -> (RecordSet, rays)`` builds records and
    ``splat_new(records)`` accumulates them into ``buffer``.  ``start_cell`` is
    the first pass's minimum spacing in pixels (the largest splat radius).
    ``timer(name)``, a context manager, times the picking as stage ``'pick'``.
    """
    timer = timer or (lambda name: contextlib.nullcontext())
    new, rays, passes, cell = [], 0, 0, float(start_cell)
    made = 0
    while True:
        with timer('pick'):
            uncovered = buffer.uncovered(gb.valid)
            left = int(dr.count(uncovered)[0])
            if left == 0 or passes >= max_passes or made >= max_new:
                break
            candidates = dr.compress(uncovered)   # later passes touch few samples
            chosen = _pick(candidates, grid, max(1, int(cell)), passes)
            if dr.width(chosen) > max_new - made:
                chosen = dr.gather(mi.UInt32, chosen, dr.arange(mi.UInt32, max_new - made))
        records, r = compute(_points(gb, chosen), passes)
        splat_new(records)
        new.append(records)
        made += len(records)
        rays += r
        passes += 1
        cell = max(1.0, cell * SHRINK)
    return PlacementResult(RecordSet.concat(new), passes, left, rays)


def _pick(candidates, grid: SampleGrid, c: int, pass_index: int):
    """Samples among ``candidates`` (indices) at least ``c`` pixels apart: the
    lowest-priority candidate of each ``c`` x ``c`` cell, kept unless a
    neighbouring cell's pick is closer than ``c`` and has a lower priority."""
    ncx = (grid.width + c - 1) // c
    ncy = (grid.height + c - 1) // c
    x, y = grid.pixel_of(candidates)
    pos = mi.Point2f(mi.Float(x), mi.Float(y))
    cx, cy = x // c, y // c
    cell = cy * ncx + cx
    salt = dr.opaque(mi.UInt32, (pass_index * 0x9E3779B9) & 0xFFFFFFFF)
    prio = candidates * PRIORITY_MUL + salt               # unique per sample
    none = 0xFFFFFFFF
    cell_prio = dr.full(mi.UInt32, none, ncx * ncy)
    dr.scatter_reduce(dr.ReduceOp.Min, cell_prio, prio, cell)
    dr.eval(cell_prio)
    winner = dr.gather(mi.UInt32, cell_prio, cell) == prio
    cell_pos = dr.zeros(mi.Point2f, ncx * ncy)
    dr.scatter(cell_pos, pos, cell, winner)
    dr.eval(cell_pos)

    keep = mi.Bool(winner)
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            if dx == 0 and dy == 0:
                continue
            ok = winner & (mi.Int32(cx) + dx >= 0) & (mi.Int32(cx) + dx < ncx) \
                & (mi.Int32(cy) + dy >= 0) & (mi.Int32(cy) + dy < ncy)
            ncell = mi.UInt32(mi.Int32(cell) + dy * ncx + dx)
            other = dr.gather(mi.UInt32, cell_prio, ncell, ok)
            other_pos = dr.gather(mi.Point2f, cell_pos, ncell, ok)
            close = dr.squared_norm(other_pos - pos) < c * c
            keep &= ~(ok & (other != none) & (other < prio) & close)
    return dr.gather(mi.UInt32, candidates, dr.compress(keep))


def place_sequential(gb: GBuffer, grid: SampleGrid, buffer: SplatBuffer,
                     compute: Callable, splat_new: Callable, max_new: int) -> PlacementResult:
    """The paper's Step 3: scan the samples in order; at each uncovered valid
    one compute a record and splat it at once.  One kernel launch per record:
    for tests on small images only."""
    if grid.count > SEQUENTIAL_MAX_SAMPLES:
        raise ValueError(f'place_sequential: {grid.count} samples; the sequential '
                         f'reference is limited to {SEQUENTIAL_MAX_SAMPLES}')
    new, rays, cursor = [], 0, 0
    todo_mask = np.array(buffer.uncovered(gb.valid), dtype=bool)
    while len(new) < max_new:
        todo = np.flatnonzero(todo_mask[cursor:])
        if todo.size == 0:
            break
        cursor += int(todo[0])
        records, r = compute(_points(gb, dr.opaque(mi.UInt32, cursor, 1)), len(new))
        splat_new(records)
        new.append(records)
        rays += r
        todo_mask = np.array(buffer.uncovered(gb.valid), dtype=bool)
    left = int(np.count_nonzero(todo_mask))
    return PlacementResult(RecordSet.concat(new), len(new), left, rays)
