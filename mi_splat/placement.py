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

from . import jit
from .gbuffer import GBuffer, SampleGrid
from .hemisphere import RecordPoints

SHRINK = 0.7            # cell size factor from one pass to the next
FLOOR_PASSES = 8        # at most so many passes at that spacing, then on to one pixel,
FLOOR_KEEP = 0.5        # ... or sooner, once a pass there leaves over half its samples
PRIORITY_MUL = 2654435761  # odd: idx * PRIORITY_MUL mod 2^32 is a permutation
PRIORITY_INV = pow(PRIORITY_MUL, -1, 1 << 32)     # ... whose inverse finds idx again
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
    left: int | None = 0   # samples left uncovered at the last pick (None: not read)
    done: bool = False


def _made(points, chosen) -> RecordPoints:
    """``points(chosen)`` for the kernels of one pass.  A pass of one pick
    computes it twice, the second marked ``pad`` (its record is neither
    splatted, counted nor kept): a width-1 array is a scalar in the kernels
    that read it, and a pass of one record would compile kernels of its own."""
    K = dr.width(chosen)
    index = chosen
    if K == 1:
        index = dr.gather(mi.UInt32, chosen, dr.zeros(mi.UInt32, 2))
        dr.eval(index)
    out = points(index)
    out.make, out.index, out.count, out.pad = points, index, dr.width(index), 2 - K if K < 2 else 0
    return out


def _points(gb, index) -> RecordPoints:
    """The record points of samples ``index`` of ``gb`` (a G-buffer, or any
    points with ``p``, ``n``, ``ng`` and ``footprint``)."""
    out = RecordPoints(gb.p, gb.n, gb.ng, gb.footprint).at(index)
    out.make, out.index = (lambda i: _points(gb, i)), index
    return out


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
    (the setting ``min_cell``) spares those twins (measured in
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

    A pass reads one number on the host: how many picks it made (their
    count sizes the records' wavefront; none means that every sample is
    covered: the candidate of lowest priority is always kept).  The
    uncovered samples are counted on the device and read only where the
    floor's rule or the result needs them.
    """
    timer = timer or (lambda name: contextlib.nullcontext())
    points = points or (lambda index: _points(gb, index))
    state = [_Progress() for _ in kinds]
    picker = _Picker(grid, len(kinds), max_passes)
    passes, cell = 0, float(start_cell)
    spent, floor, floor_passes, floor_left = 0, max(1.0, float(min_cell)), 0, None
    while True:
        work = []
        with timer('pick'):
            active = []
            for i, (kind, st) in enumerate(zip(kinds, state)):
                if st.done:
                    continue
                allowed = kind.max_new - st.made
                if budget is not None:
                    allowed = min(allowed, budget - spent)
                if passes >= max_passes or allowed <= 0:
                    st.done = True          # (its uncovered samples: those of its last pick)
                    continue
                active.append((i, kind, st, allowed))
            # (the uncovered samples are counted where the floor's rule reads
            # them, at a pass that may be a kind's last, and with a budget,
            # which one kind's picks can exhaust for all: an atomic count of
            # every uncovered sample into one entry contends at large films)
            count = floor_left is not None or (1.0 < floor and cell <= floor) \
                or passes == max_passes - 1 or budget is not None
            offers = [(i, kind.uncovered()) for i, kind, _, _ in active]
            picked = picker.pick(offers, max(1, int(cell)), passes, count)
            for (i, kind, st, allowed), (_, mask), chosen in zip(active, offers, picked):
                st.left = None              # (counted on the device)
                if dr.width(chosen) == 0:
                    st.left, st.done = 0, True
                    continue
                if dr.width(chosen) >= allowed and not count:
                    picker.count(i, passes, mask)   # (its last pass)
                if dr.width(chosen) > allowed:
                    chosen = subset(chosen, allowed, passes)
                spent += dr.width(chosen)
                work.append((kind, st, chosen))
        if not work:
            break
        if floor_left is not None and picker.left(state, passes) > FLOOR_KEEP * floor_left:
            floor = 1.0             # the last pass at the floor covered too little
        floor_left = None
        for kind, st, chosen in work:
            records, r = kind.add(_made(points, chosen), passes)
            st.new.append(records)
            st.made += len(records)
            st.rays += r
        passes += 1
        if 1.0 < floor and cell <= floor:   # a pass at the floor
            floor_passes += 1
            floor_left = picker.left(state, passes - 1)
            if floor_passes >= FLOOR_PASSES:
                floor = 1.0
        cell = max(floor, cell * SHRINK)
    if any(st.left is None for st in state):
        lefts = picker.lefts()
        for i, st in enumerate(state):
            if st.left is None:
                st.left = int(lefts[picker.last[i], i])
    return [PlacementResult(kind.concat(st.new), passes, st.left, st.rays)
            for kind, st in zip(kinds, state)]


class _Cells:
    """A pass's cells of ``c`` x ``c`` pixels: a sample's pixel, cell,
    priority and table key (the numbers are kernel inputs)."""

    def __init__(self, grid, v, by_c):
        self.grid, self.v, self.by_c = grid, v, by_c

    def of(self, idx):
        x, y = self.grid.pixel_of(idx)
        cx, cy = self.by_c.div(x), self.by_c.div(y)
        prio = idx * PRIORITY_MUL + self.v.salt                  # unique per sample
        key = (mi.UInt64(self.v.epoch) << 32) | mi.UInt64(~prio)
        return x, y, cx, cy, cy * self.v.ncx + cx, prio, key


@dr.syntax
def _offer(idx, masks, tables, counts, slots, cells):
    """Kernel one: every uncovered sample offers itself to its cell (an
    atomic maximum of its key) and, where the pass counts them, is counted.
    (Under a symbolic condition: SIMD packets with no uncovered sample do
    nothing.)"""
    any_mask = mi.Bool(False)
    for mask in masks:
        any_mask |= mask
    if any_mask:
        c = cells.value
        _, _, _, _, cell, _, key = c.of(idx)
        for mask, table, slot in zip(masks, tables, slots):
            dr.scatter_reduce(dr.ReduceOp.Max, table, key, cell, mask,
                              mode=dr.ReduceMode.Local)
            dr.scatter_reduce(dr.ReduceOp.Add, counts, mi.UInt32(1), slot,
                              mask & (c.v.count != 0), mode=dr.ReduceMode.Local)


@dr.syntax
def _kept(idx, mask, table, cells):
    """Kernel two: the samples that won their cell and that no pick in a
    neighbouring cell, closer than the cell size and of lower priority,
    overrules.  (Under symbolic conditions: SIMD packets without an
    uncovered sample, or without a cell's pick, skip the lookups.)"""
    keep = mi.Bool(False)
    if mask:
        c = cells.value
        x, y, cx, cy, cell, prio, key = c.of(idx)
        keep = mask & (dr.gather(mi.UInt64, table, cell, mask) == key)   # the cell's pick
        if keep:
            icx, icy = mi.Int32(cx), mi.Int32(cy)
            incx, incy = mi.Int32(c.v.ncx), mi.Int32(c.v.ncy)
            pos = mi.Point2f(mi.Float(x), mi.Float(y))
            c2 = mi.Float(c.v.c * c.v.c)
            for dx in (-1, 0, 1):
                for dy in (-1, 0, 1):
                    if dx != 0 or dy != 0:
                        ok = keep & (icx + dx >= 0) & (icx + dx < incx) \
                            & (icy + dy >= 0) & (icy + dy < incy)
                        other = dr.gather(mi.UInt64, table,
                                          mi.UInt32(mi.Int32(cell) + dy * incx + dx), ok)
                        ok &= mi.UInt32(other >> 32) == c.v.epoch   # a pick there in this pass
                        other_prio = ~mi.UInt32(other & 0xFFFFFFFF)
                        ox, oy = c.grid.pixel_of((other_prio - c.v.salt) * PRIORITY_INV)
                        close = dr.squared_norm(mi.Point2f(mi.Float(ox), mi.Float(oy)) - pos) < c2
                        keep &= ~(ok & (other_prio < prio) & close)
    return keep


def subset(chosen, n: int, pass_index: int):
    """``n`` of the ``chosen`` samples, pseudo-randomly (by a hash priority),
    in sample order.  (Few entries: done on the host.)"""
    idx = jit.read(chosen).astype(np.uint64)
    prio = (idx * PRIORITY_MUL + pass_index * 0x9E3779B9 + 12345) % (1 << 32)
    keep = np.sort(np.argsort(prio, kind='stable')[:n])
    return jit.host(mi.UInt32, idx[keep].astype(np.uint32))


class _Picker:
    """The picks of every pass of one placement over the samples of
    ``grid``: the lowest-priority uncovered sample of each ``c`` x ``c``
    cell, kept unless a neighbouring cell's pick is closer than ``c`` and
    has a lower priority.  Two kernels over the samples per pass, for all
    kinds at once, and a compaction per kind.

    Each kind has a table with one 64-bit entry per pixel (the most cells a
    pass can have): a pass scatters ``(pass + 1) << 32 | ~priority`` of its
    uncovered samples into their cells with an atomic maximum, so that an
    entry holds the lowest priority of the latest pass that touched it, and
    older entries read as empty: the table is cleared once, not per pass.
    A winner's sample follows from its priority (``PRIORITY_MUL`` is
    invertible modulo 2^32), so no cell stores its position.  Uncovered
    samples are counted per pass and kind on the device where a pass asks
    (:meth:`left`)."""

    def __init__(self, grid: SampleGrid, kinds: int, max_passes: int):
        self.grid, self.kinds = grid, kinds
        cells = grid.width * grid.height
        self.tables = [jit.host(mi.UInt64, np.zeros(cells, np.uint64)) for _ in range(kinds)]
        self.counts = jit.host(mi.UInt32, np.zeros((max_passes + 1) * max(kinds, 1), np.uint32))
        self.last = {}          # kind -> the last pass it picked in

    def pick(self, uncovered: list, c: int, pass_index: int, count: bool = True) -> list:
        """``[(kind index, uncovered mask), ...]`` -> the chosen samples of
        each, in sample order; ``count``: count the uncovered samples."""
        if not uncovered:
            return []
        grid = self.grid
        v = jit.values(mi.UInt32, c=c, salt=(pass_index * 0x9E3779B9) & 0xFFFFFFFF,
                       epoch=pass_index + 1, slot=pass_index * self.kinds, count=int(count),
                       ncx=(grid.width + c - 1) // c, ncy=(grid.height + c - 1) // c)
        cells = _Cells(grid, v, jit.Divisor(c))
        idx = dr.arange(mi.UInt32, grid.count)
        for i, mask in uncovered:
            self.last[i] = pass_index
        _offer(idx, [m for _, m in uncovered], [self.tables[i] for i, _ in uncovered],
               self.counts, [v.slot + i for i, _ in uncovered], jit.Hidden(cells))
        # (one kernel; it stores the masks too, which the second reads: the
        # uncovered test reads each sample's splat sums, four times a mask's bytes)
        dr.eval(*[self.tables[i] for i, _ in uncovered], *[m for _, m in uncovered])
        keeps = [_kept(idx, mask, self.tables[i], jit.Hidden(cells)) for i, mask in uncovered]
        dr.eval(*keeps)                                              # (one kernel)
        return [jit.compress(keep) for keep in keeps]

    def count(self, i: int, pass_index: int, mask):
        """Count kind ``i``'s uncovered samples ``mask`` at the pick of
        ``pass_index``, which did not count them."""
        dr.scatter_reduce(dr.ReduceOp.Add, self.counts, dr.count(mask),
                          jit.one(mi.UInt32, pass_index * self.kinds + i))

    def lefts(self) -> np.ndarray:
        """The uncovered samples at each pass's pick, (pass, kind): a host read."""
        return jit.read(self.counts).reshape(-1, max(self.kinds, 1))

    def left(self, state: list, pass_index: int) -> int:
        """The uncovered samples of every kind at the pick of ``pass_index``
        (a kind done before it counts those of its last pick)."""
        lefts = self.lefts()
        return sum(st.left if st.left is not None else
                   int(lefts[min(pass_index, self.last[i]), i])
                   for i, st in enumerate(state))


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
