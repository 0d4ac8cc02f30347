"""Radiance cache splatting (Algorithm 1): records onto the splat buffer.

Each record k can only contribute inside the sphere ``|p - p_k| <= a R_k``
(Eq. 4).  The sphere's bounding box on the image is enumerated as 16 x 16
pixel tiles (:func:`prepare`: one kernel for the boxes, one prefix sum);
each (record, tile) pair is taken by 16 lanes of one kernel, one per pixel
column of the tile (:func:`apply`).  A lane reads its record once, then
walks down the column's rows inside the box and the samples of each pixel:
it evaluates the weight (Eq. 2), tests it (Eq. 3), extrapolates the record
with its gradients (Eq. 8) and scatter-adds ``w E'`` and ``w`` into the
splat buffer.  The kernel has a fixed number of lanes, each slot of 16
lanes taking pairs until their total, which it reads on the device: the
number of pairs never goes through the host, and no launch depends on it.
The tile indirection keeps the enumeration cheap (only the short (record,
tile) list needs a binary search), and a lane reads its record once per
column rather than once per sample (docs/design.md has the measurements
behind these choices).
"""

from __future__ import annotations

from dataclasses import dataclass

import drjit as dr
import mitsuba as mi
import numpy as np

from . import jit
from .camera import Camera
from .gbuffer import GBuffer, SampleGrid
from .records import SECTORS, RecordSet

TILE = 16                 # tile edge in pixels
W_MAX = 1e4               # weight cap: Eq. (2) is infinite at p = p_k, n = n_k
# Fraction of a R_k a record may lie in front of the tangent plane at p (Ward's
# behind test): at 0.05 the Cornell box's ceiling seen through the 1-cm gap
# above its light took the light's records (83% of a near-converged render's
# error at 512^2; docs/decisions/radius-rules.md)
BEHIND_TOLERANCE = 0.02
FILL_TILES = (16, 64)     # tile sizes (pixels) of the hole-filling estimate
# Plain atomics: on the LLVM backend 'Auto' makes per-thread copies of the
# whole buffer for every splat call (docs/measurements.md, Small images)
SCATTER = dr.ReduceMode.Direct
TILE_REDUCE = dr.ReduceMode.Local


@dataclass(frozen=True)
class Weighting:
    """How a kind of record weighs its contributions: its accuracy a (Eq. 3:
    a record counts at p if w_k(p) >= 1/a) and whether the accumulated
    weight is ``w - 1/a`` (``smooth``) rather than ``w``: it then falls to
    zero at the edge of a record's sphere instead of jumping from 1/a to 0
    there, so the normalised image has no seams where a record's influence
    ends (the discs that show in the indirect light with Eq. 2 as it
    stands).  The test of Eq. (3) is the same either way.  ``normal_weight``
    scales Eq. (2)'s normal term (1: the paper; see :func:`record_weight`)."""
    accuracy: float
    smooth: bool = False
    normal_weight: float = 1.0

    @property
    def coverage(self) -> float:
        """The weight sum at which a sample is covered: one record passing
        Eq. (3) reaches 1/a (a positive sum, with smooth weights)."""
        return 1e-30 if self.smooth else 1.0 / self.accuracy

    @property
    def dev(self):
        """``accuracy``, its inverse, ``normal_weight`` and ``coverage`` as
        kernel inputs (:func:`mi_splat.jit.values`; made at each use: a
        kernel input kept from an earlier pass would order the kernel's
        inputs otherwise, and compile a variant of it)."""
        return jit.values(mi.Float, accuracy=self.accuracy, inv=1.0 / self.accuracy,
                          kappa=self.normal_weight, coverage=self.coverage)

    def accumulated(self, w):
        return w - self.dev.inv if self.smooth else w

    def covered(self, buffer: 'SplatBuffer', valid) -> mi.Bool:
        return valid & (buffer.w >= self.dev.coverage)

    def uncovered(self, buffer: 'SplatBuffer', valid) -> mi.Bool:
        """Eq. (10): valid samples that no record reaches yet."""
        return valid & (buffer.w < self.dev.coverage)


@dataclass
class SplatWork:
    """The pairs a splat enumerated (radiance records: ``candidates``) and
    that passed Eq. (3), ``flat`` (normals agree) or ``tilted``."""
    candidates: int = 0
    flat: int = 0
    tilted: int = 0

    def __add__(self, other: 'SplatWork') -> 'SplatWork':
        return SplatWork(self.candidates + other.candidates, self.flat + other.flat,
                         self.tilted + other.tilted)


@dataclass
class SplatTarget:
    """The samples records are splatted onto: the G-buffer, its sensor and
    sample grid, and the bounding box (lo, hi) of each TILE x TILE pixel
    tile's valid sample positions (empty boxes have lo > hi), for culling."""
    gb: GBuffer
    sensor: mi.Sensor
    grid: SampleGrid
    tiles: tuple

    @staticmethod
    def of(gb: GBuffer, sensor: mi.Sensor, grid: SampleGrid,
           evaluate: bool = True) -> 'SplatTarget':
        """The target of ``gb``; without ``evaluate`` the tiles' boxes are
        left to the kernel that next evaluates the G-buffer (they are
        atomics over its samples: the same kernel, when its fields are not
        evaluated yet)."""
        ntx = (grid.width + TILE - 1) // TILE
        tiles = ntx * ((grid.height + TILE - 1) // TILE)
        x, y = grid.pixel_of(dr.arange(mi.UInt32, grid.count))
        tile = (y // TILE) * ((grid.dev.width + TILE - 1) // TILE) + x // TILE
        inf = np.full(tiles, np.inf, np.float32)
        lo = mi.Point3f(*[jit.host(mi.Float, inf) for _ in range(3)])   # (no launch)
        hi = mi.Point3f(*[jit.host(mi.Float, -inf) for _ in range(3)])
        for a in range(3):
            dr.scatter_reduce(dr.ReduceOp.Min, lo[a], gb.p[a], tile, gb.valid,
                              mode=TILE_REDUCE)
            dr.scatter_reduce(dr.ReduceOp.Max, hi[a], gb.p[a], tile, gb.valid,
                              mode=TILE_REDUCE)
        if evaluate:
            dr.eval(lo, hi)
        return SplatTarget(gb, sensor, grid, (lo, hi))


class SplatBuffer:
    """Per-sample sums of ``w E'`` (RGB) and of the accumulated weights
    ``w`` (paper, Section 4.1); how weights accumulate is the kind's
    :class:`Weighting`.  One array of four floats per sample (one fill, and
    the four atomics of a contribution are neighbours); ``E`` and ``w``
    read it."""

    def __init__(self, count: int):
        if 4 * count >= 1 << 32:
            raise ValueError(f'radiance_cache_splat: {count} samples in one band are more than '
                             'a splat buffer indexes; use fewer samples per pixel')
        self.count = count
        # (evaluated now: a buffer of literal zeros would make the first
        # pass's kernels read a constant, variants of their own)
        self.data = dr.zeros(mi.Float, 4 * count)
        dr.make_opaque(self.data)

    def _channel(self, c) -> mi.Float:
        return dr.gather(mi.Float, self.data, dr.arange(mi.UInt32, self.count) * 4 + c)

    @property
    def E(self) -> list:
        return [self._channel(c) for c in range(3)]

    @property
    def w(self) -> mi.Float:
        return self._channel(3)

    def add(self, sample, w, value, active=True):
        """Scatter-add one contribution per lane: ``w value`` and ``w`` (an
        accumulated weight, :meth:`Weighting.accumulated`) at ``sample``."""
        base = sample * 4
        for c in range(3):
            dr.scatter_reduce(dr.ReduceOp.Add, self.data, w * value[c], base + c, active,
                              mode=SCATTER)
        dr.scatter_reduce(dr.ReduceOp.Add, self.data, w, base + 3, active, mode=SCATTER)

    def eval(self):
        dr.eval(self.data)
        return self

    def normalized(self) -> mi.Color3f:
        """Eq. (1): weighted sum divided by the sum of weights (zero where no
        record contributes)."""
        w = self.w
        inv = dr.select(w > 0, dr.rcp(w), 0.0)
        E = self.E
        return mi.Color3f(E[0] * inv, E[1] * inv, E[2] * inv)

    def filled(self, covered, valid, grid: SampleGrid, holes: bool = True) -> mi.Color3f:
        """Eq. (1) where records cover a sample (``covered``); elsewhere
        among the ``valid`` samples (a progressive
        frame whose record budget ran out, or a bound on records or passes)
        a hole-filling estimate: the mean of the covered samples in the
        sample's 16 x 16 pixel tile, else in its 64 x 64 tile, else in the
        whole image (zero only when no sample is covered at all).  Without
        ``holes`` (the caller knows every valid sample is covered) it is
        Eq. (1) alone."""
        value = self.normalized()
        if not holes:
            return value
        hole = valid & ~covered
        x, y = grid.pixel_of(dr.arange(mi.UInt32, grid.count))
        result, need = mi.Color3f(value), mi.Bool(hole)
        for size in FILL_TILES + (None,):
            if size is None:
                cell, cells = mi.UInt32(0) * x, 1
            else:
                ntx = (grid.width + size - 1) // size
                cell = (y // size) * ((grid.dev.width + size - 1) // size) + x // size
                cells = ntx * ((grid.height + size - 1) // size)
            sums = dr.zeros(mi.Color3f, cells)
            count = dr.zeros(mi.Float, cells)
            dr.scatter_reduce(dr.ReduceOp.Add, sums, value, cell, covered,
                              mode=dr.ReduceMode.Local)
            dr.scatter_reduce(dr.ReduceOp.Add, count, 1.0, cell, covered,
                              mode=dr.ReduceMode.Local)
            n = dr.gather(mi.Float, count, cell)
            ok = need & (n > 0)
            result = dr.select(ok, dr.gather(mi.Color3f, sums, cell) / dr.maximum(n, 1.0), result)
            need &= ~ok
        return result


# ----------------------------------------------------------------------------
#                      Bounding boxes of the spheres I_k
# ----------------------------------------------------------------------------

def _near_clip(sensor) -> float:
    return float(sensor.near_clip()) if hasattr(sensor, 'near_clip') else 0.0


def project(sensor: mi.Sensor, p: mi.Point3f):
    """Film position of points ``p`` in pixels relative to the crop window, by
    the sensor's own projection, and whether each lies in front of the near
    plane (:meth:`mi_splat.camera.Camera.project`)."""
    return Camera.of(sensor).project(p)


def _circle_of_confusion(sensor: mi.Sensor, depth: list, plane):
    """For a thin lens, the radius in pixels of the largest circle of
    confusion over the camera-space ``depth`` values (clamped in front of
    the ``plane``): a point at depth z is imaged as a disc of radius
    A |z - F| / z in the focus plane (aperture radius A, focus distance F),
    F 2 tan(fov_x / 2) / width wide per pixel there.  None for other sensors."""
    if sensor.class_name() != 'ThinLensCamera':
        return None
    params = mi.traverse(sensor)
    A = float(params['aperture_radius'][0] if dr.depth_v(params['aperture_radius'])
              else params['aperture_radius'])
    F = float(params['focus_distance'][0] if dr.depth_v(params['focus_distance'])
              else params['focus_distance'])
    fov = float(params['x_fov'][0])
    width = float(sensor.film().size()[0])
    per_pixel = 2.0 * F * np.tan(np.radians(fov) / 2.0) / width
    v = jit.values(mi.Float, A=A / per_pixel, F=F)
    radius = mi.Float(0.0)
    for z in depth:
        z = dr.maximum(z, plane)
        radius = dr.maximum(radius, v.A * dr.abs(z - v.F) / z)
    return mi.Vector2f(radius + 1.0, radius + 1.0)


def project_boxes(records: RecordSet, sensor: mi.Sensor, grid: SampleGrid, accuracy):
    """Inclusive pixel box (x0, y0, x1, y1) on ``grid`` of each record's sphere
    of influence, and whether it is non-empty.

    The sphere's bounding cube, clipped to the part in front of the camera's
    near plane, is projected with the sensor's own projection
    (``Sensor.sample_direction``): its front corners, and the points where
    its edges cross the near plane.  Their hull is a conservative box; a
    cube wholly behind the camera gives none (a walkthrough leaves many
    records behind it).  A thin lens images a point as a disc (its circle
    of confusion) around the pinhole projection: the box is widened by the
    largest disc over the cube's depths.  Other sensors with an aperture get
    the whole grid.  (Every number is a kernel input: a new film, crop or
    accuracy compiles nothing.)
    """
    if isinstance(accuracy, (int, float)):
        accuracy = jit.one(mi.Float, accuracy)
    r = accuracy * records.R
    d = grid.dev
    gw, gh = mi.Int32(d.width), mi.Int32(d.height)
    gwf, ghf = mi.Float(d.width), mi.Float(d.height)
    shift = mi.Vector2f(d.cx - d.ox, d.cy - d.oy)
    lo = mi.Vector2f(dr.inf)
    hi = mi.Vector2f(-dr.inf)
    to_camera = sensor.world_transform().inverse()
    plane = jit.one(mi.Float, max(_near_clip(sensor), 1e-6) * 1.001)   # just in front of it
    corners = [records.p + r * mi.ScalarVector3f([1.0 if c & (1 << a) else -1.0
                                                  for a in range(3)]) for c in range(8)]
    depth = [(to_camera @ c).z for c in corners]
    any_front = mi.Bool(False)

    projector = Camera.of(sensor).projector()      # (its inputs once, for the 20 points)

    def include(point, active):
        nonlocal lo, hi
        uv, _ = projector(point)
        uv = uv + shift
        lo = dr.select(active, dr.minimum(lo, uv), lo)
        hi = dr.select(active, dr.maximum(hi, uv), hi)

    for c in range(8):
        front = depth[c] > plane
        any_front |= front
        include(corners[c], front)
    for c in range(8):                       # the 12 edges: corners one bit apart
        for a in range(3):
            e = c | (1 << a)
            if e == c:
                continue
            crosses = (depth[c] > plane) != (depth[e] > plane)
            t = (plane - depth[c]) / dr.select(crosses, depth[e] - depth[c], 1.0)
            include(dr.lerp(corners[c], corners[e], t), crosses)
    blur = _circle_of_confusion(sensor, depth, plane)
    if blur is not None:                     # a thin lens: the pinhole box, widened
        lo, hi = lo - blur, hi + blur
    whole = mi.Bool(sensor.needs_aperture_sample() and blur is None)
    x0 = dr.select(whole, 0, dr.clip(mi.Int32(dr.floor(dr.maximum(lo.x, -2.0))) - 1, 0, gw - 1))
    y0 = dr.select(whole, 0, dr.clip(mi.Int32(dr.floor(dr.maximum(lo.y, -2.0))) - 1, 0, gh - 1))
    x1 = dr.select(whole, gw - 1, dr.clip(mi.Int32(dr.floor(dr.minimum(hi.x, gwf + 2.0))) + 1,
                                          -1, gw - 1))
    y1 = dr.select(whole, gh - 1, dr.clip(mi.Int32(dr.floor(dr.minimum(hi.y, ghf + 2.0))) + 1,
                                          -1, gh - 1))
    inside = whole | ((hi.x >= -1) & (hi.y >= -1) & (lo.x <= gwf + 1) & (lo.y <= ghf + 1))
    visible = any_front | whole
    nonempty = inside & visible & (x1 >= x0) & (y1 >= y0) & dr.isfinite(r)
    return x0, y0, x1, y1, nonempty


# ----------------------------------------------------------------------------
#                       Algorithm 1, one kernel per batch
# ----------------------------------------------------------------------------

def record_weight(p, n, pk, nk, Rk, normal_weight=1.0):
    """Eq. (2): w_k(p) = 1 / (|p - p_k| / R_k + kappa sqrt(1 - n . n_k)), capped.

    kappa = ``normal_weight`` is 1 in the paper.  With rotational gradients
    Eq. (8) removes the first-order change of E under a rotation of the
    normal, so the error left grows as the square of the angle, as the
    translational error does with translational gradients; kappa < 1 lets a
    record reach further round a curved surface (the ``normal_weight``
    parameter, measured in docs/measurements.md).

    For unit normals ``1 - n . n_k = |n - n_k|^2 / 2``; the latter keeps its
    precision in float32 when the normals are nearly equal, where
    ``1 - n . n_k`` cancels and its square root would amplify the error."""
    err = dr.norm(p - pk) / Rk + dr.norm(n - nk) * (dr.sqrt(0.5) * normal_weight)
    return dr.rcp(dr.maximum(err, 1.0 / W_MAX))


def extrapolate(E, grad_r, grad_t, p, n, pk, nk):
    """Eq. (8): E'_k = E_k + grad_r (n_k x n) + grad_t (p - p_k), never negative."""
    dE = grad_r @ dr.cross(nk, n) + grad_t @ mi.Vector3f(p - pk)
    return dr.maximum(E + mi.Color3f(dE), 0.0)


def contributes(w, p, n, pk, nk, Rk, accuracy):
    """Eq. (3), w >= 1/a, and Ward's test that the record does not lie in front
    of the tangent plane at p (which would leak light from occluders)."""
    front = dr.dot(p - pk, 0.5 * (n + nk)) < -BEHIND_TOLERANCE * accuracy * Rk
    return (w >= 1.0 / accuracy) & ~front


def sector_test(near, nk):
    """The test of a record's directional reach (``sector_bound``) for the
    records of normals ``nk``: ``(p, pk, k, active) -> Bool``, whether ``p``
    lies within record ``k``'s reach toward the azimuth sector of
    ``p - p_k`` in its tangent plane (the axes of ``mi.Frame3f(n_k)``, its
    hemisphere rays' frame, built here once, outside a caller's loop over
    samples).  ``near`` holds SECTORS reaches per record, past which a
    surface the record's grazing rays met there (a ledge, a step, a wall)
    stands between it and p; without them (``None``) every p passes."""
    if near is None:
        return lambda p, pk, k, active: mi.Bool(True)
    frame = mi.Frame3f(nk)
    s, t = frame.s, frame.t

    def within(p, pk, k, active):
        v = mi.Vector3f(p - pk)
        phi = dr.atan2(dr.dot(v, t), dr.dot(v, s))
        phi = dr.select(phi < 0.0, phi + dr.two_pi, phi)
        sector = dr.minimum(mi.UInt32(phi * (SECTORS / dr.two_pi)), SECTORS - 1)
        return dr.norm(v) <= dr.gather(mi.Float, near, k * SECTORS + sector, active)
    return within


@dataclass
class Boxes:
    """Records ready to splat (:func:`prepare`): each record's pixel box
    (x0, y0, x1, y1), its first tile (tx0, ty0), its tiles across (ntx) and
    in all (count), and ``offsets``, the exclusive prefix sum of the counts
    (which record a (record, tile) pair belongs to)."""
    records: RecordSet
    x0: mi.Int32
    y0: mi.Int32
    x1: mi.Int32
    y1: mi.Int32
    tx0: mi.Int32
    ty0: mi.Int32
    ntx: mi.Int32
    count: mi.UInt32
    offsets: mi.UInt32


def prepare(records: RecordSet, target: SplatTarget, weighting: Weighting,
            counters=None) -> Boxes | None:
    """Each record's box of tiles (:func:`project_boxes`), evaluated in one
    kernel with the records themselves where they are not yet (a new pass's
    records: their computation and their boxes are one kernel), then the
    offsets of their (record, tile) pairs (a prefix sum).  With ``counters``
    the tiles are counted (``splat_tiles``)."""
    if records is None or len(records) == 0:
        return None
    grid = target.grid
    x0, y0, x1, y1, nonempty = project_boxes(records, target.sensor, grid,
                                             weighting.dev.accuracy)
    # (records computed only to keep arrays two wide get no tiles; the test
    # is in every kernel, so that it is the same kernel for any records)
    K = len(records)
    nonempty &= dr.arange(mi.UInt32, K) < jit.one(mi.UInt32, K - getattr(records, 'pad', 0))
    tx0, ty0 = x0 // TILE, y0 // TILE
    ntx = dr.select(nonempty, x1 // TILE - tx0 + 1, 0)
    nty = dr.select(nonempty, y1 // TILE - ty0 + 1, 0)
    count = mi.UInt32(ntx * nty)
    if counters is not None:
        counters.add('splat_tiles', count)
    dr.eval(*[v for _, v in records.items()], x0, y0, x1, y1, tx0, ty0, ntx, count)
    return Boxes(records, x0, y0, x1, y1, tx0, ty0, ntx, count, dr.prefix_sum(count))


def splat(records: RecordSet | None, target: SplatTarget, buffer: SplatBuffer,
          weighting: Weighting, counters=None) -> int:
    """Accumulate ``records`` into ``buffer`` (in place).  Without
    ``counters``, returns the number of (record, sample) pairs in the
    records' tiles (the work enumerated: a host read); with, their tiles
    are counted there (``splat_tiles``) and 0 is returned."""
    own = counters is None
    counters = jit.Counters() if own else counters
    boxes = prepare(records, target, weighting, counters)
    if boxes is None:
        return 0
    apply(boxes, target, buffer, weighting)
    return counters.read()['splat_tiles'] * TILE * TILE * target.grid.spp if own else 0


def apply(boxes: Boxes, target: SplatTarget, buffer: SplatBuffer, weighting: Weighting):
    """Algorithm 1 over the (record, tile) pairs of ``boxes``: one kernel of
    a fixed number of lanes, TILE per pair slot, each slot taking pairs
    ``slot, slot + slots, ...`` until the total (read on the device: no host
    read, no kernel that depends on the number of pairs)."""
    grid = target.grid
    K = len(boxes.records)
    tiles = ((grid.width + TILE - 1) // TILE) * ((grid.height + TILE - 1) // TILE)
    bits = int(min(MAX_SLOTS, max(MIN_SLOTS, 2 * tiles)) - 1).bit_length()
    _splat_lanes(boxes, target, weighting, buffer, K, bits)
    buffer.eval()


# Pair slots of one splat launch (TILE lanes each), a power of two: enough
# lanes to fill every thread, few enough that idle slots cost nothing
MIN_SLOTS = 4096
MAX_SLOTS = 1 << 16


def _reversed(v, bits: int):
    """The lowest ``bits`` bits of ``v`` in reverse order.  Slot s takes pair
    reversed(s) first: however few the pairs, the slots that have one are
    spread over the whole launch, so that every thread's blocks of lanes
    (16384 each on the LLVM backend) get their share."""
    v = mi.UInt32(v)
    for shift, mask in ((1, 0x55555555), (2, 0x33333333), (4, 0x0F0F0F0F), (8, 0x00FF00FF)):
        v = ((v >> shift) & mask) | ((v & mask) << shift)
    v = (v >> 16) | (v << 16)
    return v >> (32 - bits)


def sphere_meets_tile(pk, r, tile_x, tile_y, bounds, ntx, active):
    """Whether a record's sphere of influence (centre ``pk``, radius ``r``)
    reaches the bounding box of tile (tile_x, tile_y)."""
    lo, hi = bounds
    tile = mi.UInt32(tile_y) * ntx + mi.UInt32(tile_x)
    t_lo = dr.gather(mi.Point3f, lo, tile, active)
    t_hi = dr.gather(mi.Point3f, hi, tile, active)
    nearest = dr.clip(pk, t_lo, t_hi)
    return (t_lo.x <= t_hi.x) & (dr.squared_norm(nearest - pk) <= dr.square(r))


@dr.syntax
def find_owner(offsets, count, q):
    """The last index i < ``count`` with ``offsets[i] <= q`` (offsets
    non-decreasing from 0): which record an expanded lane belongs to.  A
    symbolic loop with the bound as a kernel input (``count``: an int or a
    UInt32), so a growing cache reuses the compiled kernel
    (``dr.binary_search`` unrolls log2(count) steps with literal bounds)."""
    lo = mi.UInt32(0)
    hi = (jit.one(mi.UInt32, count) if isinstance(count, int) else mi.UInt32(count)) + 0 * q
    while hi - lo > 1:
        mid = (lo + hi) >> 1
        ok = dr.gather(mi.UInt32, offsets, mid) <= q
        lo = dr.select(ok, mid, lo)
        hi = dr.select(ok, hi, mid)
    return lo


def pair_tile(offsets, ntx_r, tx0, ty0, K, q):
    """The (record, tile) pair ``q`` of boxes' ``offsets`` (each record's
    box of ``ntx_r`` x ... tiles from (``tx0``, ``ty0``)): its record ``k``
    and tile.  The one enumeration of record-sample pairs of both splats."""
    k = find_owner(offsets, K, q)
    t = q - dr.gather(mi.UInt32, offsets, k)
    n_x = mi.UInt32(dr.maximum(dr.gather(mi.Int32, ntx_r, k), 1))
    t_y = t // n_x
    tile_x = dr.gather(mi.Int32, tx0, k) + mi.Int32(t - t_y * n_x)
    tile_y = dr.gather(mi.Int32, ty0, k) + mi.Int32(t_y)
    return k, tile_x, tile_y


@dr.syntax
def _splat_lanes(boxes, target, weighting, buffer, K_host, bits):
    """One lane per (pair slot, pixel column of a tile): for each of its
    slot's pairs the record is read once, then the lane walks down the
    column's rows inside the record's box, and the samples of each pixel,
    accumulating every sample that passes Eq. (3)."""
    # (plain values in the symbolic loop: Dr.Jit would treat a dataclass as
    # loop state)
    records, gb, grid = boxes.records, target.gb, target.grid
    offsets, counts, ntx_r = boxes.offsets, boxes.count, boxes.ntx
    tx0, ty0, bx0, by0, bx1, by1 = boxes.tx0, boxes.ty0, boxes.x0, boxes.y0, boxes.x1, boxes.y1
    bounds, near = target.tiles, records.near
    slots_host = 1 << bits
    v = jit.values(mi.UInt32, K=K_host, slots=slots_host)
    d, wd = grid.dev, weighting.dev
    accuracy, kappa, inv_a = wd.accuracy, wd.kappa, wd.inv
    less = inv_a if weighting.smooth else mi.Float(0.0)     # w - 1/a: smooth weights
    spp, width = d.spp, d.width
    step = (width - 1) * spp                 # (from a row's last sample to the next's first)
    ntx_img = (d.width + TILE - 1) // TILE
    lane = dr.arange(mi.UInt32, slots_host * TILE)
    col = mi.Int32(lane & (TILE - 1))        # (TILE = 16)
    last = dr.maximum(v.K, 1) - 1
    total = dr.gather(mi.UInt32, offsets, last) + dr.gather(mi.UInt32, counts, last)
    q = _reversed(lane >> 4, bits)
    while q < total:
        k, tile_x, tile_y = pair_tile(offsets, ntx_r, tx0, ty0, v.K, q)
        pk = dr.gather(mi.Point3f, records.p, k)
        Rk = dr.gather(mi.Float, records.R, k)
        # Tile culling: the pair counts if the sphere reaches the bounding
        # box of the tile's visible points (depth complexity: most of a
        # record's box shows surfaces far in front of or behind its sphere)
        meets = sphere_meets_tile(pk, accuracy * Rk, tile_x, tile_y, bounds, ntx_img, True)
        px = tile_x * TILE + col
        x0, y0, x1, y1 = [dr.gather(mi.Int32, b, k) for b in (bx0, by0, bx1, by1)]
        column = meets & (px >= x0) & (px <= x1)
        y_tile = tile_y * TILE
        row0 = dr.maximum(y0, y_tile)
        rows = dr.select(column, dr.minimum(y1, y_tile + (TILE - 1)) - row0 + 1, 0)

        nk = dr.gather(mi.Vector3f, records.n, k, column)
        Ek = dr.gather(mi.Color3f, records.E, k, column)
        grad_r = dr.gather(mi.Matrix3f, records.grad_r, k, column)
        grad_t = dr.gather(mi.Matrix3f, records.grad_t, k, column)
        within_sector = sector_test(near, nk)   # (the record's axes, once per pair)

        n_samples = mi.UInt32(dr.maximum(rows, 0)) * spp
        i = mi.UInt32(0)
        s = mi.UInt32(0)
        sample = mi.UInt32(row0 * mi.Int32(width) + px) * spp
        while i < n_samples:
            active = dr.gather(mi.Bool, gb.valid, sample)
            p = dr.gather(mi.Point3f, gb.p, sample, active)
            n = dr.gather(mi.Vector3f, gb.n, sample, active)
            w = record_weight(p, n, pk, nk, Rk, kappa)                  # Eq. (2)
            active &= contributes(w, p, n, pk, nk, Rk, accuracy)        # Eq. (3)
            active &= within_sector(p, pk, k, active)                   # (sector_bound)
            E = extrapolate(Ek, grad_r, grad_t, p, n, pk, nk)           # Eq. (8)
            buffer.add(sample, w - less, E, active)
            s += 1
            wrap = s >= spp
            sample = dr.select(wrap, sample + 1 + step, sample + 1)
            s = dr.select(wrap, 0, s)
            i += 1
        q += v.slots
