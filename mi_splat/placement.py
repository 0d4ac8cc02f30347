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
from dataclasses import dataclass, field

import drjit as dr
import mitsuba as mi
import numpy as np

from .gbuffer import GBuffer, SampleGrid
from .hemisphere import RecordPoints

SHRINK = 0.7            # cell size factor from one pass to the next
MIN_CELL = 0.75         # the last passes' spacing, in units of the smallest splat radius
FLOOR_PASSES = 8        # at most so many passes at that spacing, then on to one pixel,
FLOOR_KEEP = 0.5        # ... or sooner, once a pass there leaves over half its samples
PRIORITY_MUL = 2654435761  # odd: idx * PRIORITY_MUL mod 2^32 is a permutation
SEQUENTIAL_MAX_SAMPLES = 1 << 18


@dataclass
class PlacementResult:
    records: object | None      # the new records (already splatted)
    passes: int
    uncovered: int              # valid samples still uncovered at the end
    rays: int


# A kind of record during one render, as placement sees it
# (mi_splat.pipeline.KindRun): ``uncovered()`` the samples it must still
# cover, ``max_new`` the records it may add, ``add(points, pass_index) ->
# (records, rays)`` computes records at points and splats them, and
# ``concat(parts)`` joins record sets.


@dataclass
class _Progress:
    """One kind's progress through the passes."""
    new: list = field(default_factory=list)    # record sets made, one per pass
    rays: int = 0
    made: int = 0
    left: int = 0       # samples left uncovered at the last pick
    done: bool = False


def _points(gb, index) -> RecordPoints:
    """The record points of samples ``index`` of ``gb`` (a G-buffer, or any
    points with ``p``, ``n``, ``ng`` and ``footprint``)."""
    return RecordPoints(gb.p, gb.n, gb.ng, gb.footprint).at(index)


def place_parallel(gb: GBuffer, grid: SampleGrid, kinds: list, start_cell: float,
                   max_passes: int, timer=None, budget: int | None = None,
                   min_cell: float = 1.0, points=None) -> list:
    """Passes of (pick well-separated uncovered samples, compute, splat), for
    every kind of record in each pass; one :class:`PlacementResult` per kind.

    ``start_cell`` is the first pass's minimum spacing in pixels (the
    largest splat radius); the spacing shrinks by ``SHRINK`` per pass down to
    ``min_cell``.  Picks of one pass are computed together, blind to each
    other: picks closer than a record's splat radius mostly cover each
    other's samples, so ``min_cell`` near the smallest splat radius
    (:data:`MIN_CELL`) spares those twins (measured in
    docs/measurements.md: a quarter fewer records at the same error, fewer
    than the paper's sequential scan).  The spacing shrinks on to one pixel
    once a pass at the floor leaves over :data:`FLOOR_KEEP` of its samples
    uncovered, or after :data:`FLOOR_PASSES` passes there: where what is
    left is thin (poles, wires) a pass at the floor covers little, and every
    pass has a fixed cost that grows with the scene's shapes (its kernels
    dispatch over every BSDF).  ``budget`` bounds the new records of all kinds
    together (a progressive frame); when a pass's picks exceed what is left,
    a pseudo-random subset of them is kept, so a frame's records spread over
    the image rather than filling it from the top.  ``timer(name)``, a
    context manager, times the picking as stage ``'pick'``.  ``points(index)``
    gives the record points of samples ``index`` (default: from ``gb``'s
    fields; a lean G-buffer, :func:`mi_splat.gbuffer.build`, has none of its own).
    """
    timer = timer or (lambda name: contextlib.nullcontext())
    points = points or (lambda index: _points(gb, index))
    state = [_Progress() for _ in kinds]
    passes, cell = 0, float(start_cell)
    spent, floor, floor_passes, floor_left = 0, max(1.0, float(min_cell)), 0, None
    while True:
        work = []
        with timer('pick'):
            for kind, st in zip(kinds, state):
                if st.done:
                    continue
                # (later passes touch few samples; the count is the width)
                candidates = dr.compress(kind.uncovered())
                st.left = dr.width(candidates)
                allowed = kind.max_new - st.made
                if budget is not None:
                    allowed = min(allowed, budget - spent)
                if st.left == 0 or passes >= max_passes or allowed <= 0:
                    st.done = True
                    continue
                chosen = pick(candidates, grid, max(1, int(cell)), passes)
                if dr.width(chosen) > allowed:
                    chosen = subset(chosen, allowed, passes)
                spent += dr.width(chosen)
                work.append((kind, st, chosen))
        if not work:
            break
        left = sum(st.left for st in state)
        if floor_left is not None and left > FLOOR_KEEP * floor_left:
            floor = 1.0         # the last pass at the floor covered too little
        floor_left = None
        for kind, st, chosen in work:
            records, r = kind.add(points(chosen), passes)
            st.new.append(records)
            st.made += len(records)
            st.rays += r
        passes += 1
        if 1.0 < floor and cell <= floor:   # a pass at the floor
            floor_passes += 1
            floor_left = left
            if floor_passes >= FLOOR_PASSES:
                floor = 1.0
        cell = max(floor, cell * SHRINK)
    return [PlacementResult(kind.concat(st.new), passes, st.left, st.rays)
            for kind, st in zip(kinds, state)]


def subset(chosen, n: int, pass_index: int):
    """``n`` of the ``chosen`` samples, pseudo-randomly (by a hash priority),
    in sample order.  (Few entries: done on the host.)"""
    idx = np.array(chosen, dtype=np.uint64)
    prio = (idx * PRIORITY_MUL + pass_index * 0x9E3779B9 + 12345) % (1 << 32)
    keep = np.sort(np.argsort(prio, kind='stable')[:n])
    return mi.UInt32(idx[keep].astype(np.uint32))


def pick(candidates, grid: SampleGrid, c: int, pass_index: int):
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


def place_sequential(gb: GBuffer, grid: SampleGrid, kinds: list, points=None) -> list:
    """The paper's Step 3: scan the samples in order; at each sample that a
    kind must cover and no record of that kind covers yet, compute a record
    and splat it at once.  One kernel launch per record: for tests on small
    images only.  ``points`` as for :func:`place_parallel`."""
    points = points or (lambda index: _points(gb, index))
    if grid.count > SEQUENTIAL_MAX_SAMPLES:
        raise ValueError(f'place_sequential: {grid.count} samples; the sequential '
                         f'reference is limited to {SEQUENTIAL_MAX_SAMPLES}')
    results = []
    for kind in kinds:
        new, rays, cursor = [], 0, 0
        todo_mask = np.array(kind.uncovered(), dtype=bool)
        while len(new) < kind.max_new:
            todo = np.flatnonzero(todo_mask[cursor:])
            if todo.size == 0:
                break
            cursor += int(todo[0])
            records, r = kind.add(points(dr.opaque(mi.UInt32, cursor, 1)), len(new))
            new.append(records)
            rays += r
            todo_mask = np.array(kind.uncovered(), dtype=bool)
        results.append(PlacementResult(kind.concat(new), len(new),
                                       int(np.count_nonzero(todo_mask)), rays))
    return results
