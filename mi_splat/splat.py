"""Radiance cache splatting (Algorithm 1): records onto the splat buffer.

Each record k can only contribute inside the sphere ``|p - p_k| <= a R_k``
(Eq. 4).  The sphere's bounding box on the image is enumerated as 16 x 16
pixel tiles; every (record, tile) pair expands to 16 lanes of one kernel, one
per pixel column of the tile.  A lane reads its record once, then walks down
the column's rows inside the box and the samples of each pixel: it evaluates
the weight (Eq. 2), tests it (Eq. 3), extrapolates the record with its
gradients (Eq. 8) and scatter-adds ``w E'`` and ``w`` into the splat buffer.
The tile indirection keeps the expansion cheap (a lane finds its pair with a
shift; only the short (record, tile) list needs a binary search), and a lane
reads its record once per column rather than once per sample
(docs/design.md has the measurements behind these choices).
"""

from __future__ import annotations

from dataclasses import dataclass

import drjit as dr
import mitsuba as mi
import numpy as np

from .gbuffer import GBuffer, SampleGrid
from .records import SECTORS, RecordSet

TILE = 16                 # tile edge in pixels
W_MAX = 1e4               # weight cap: Eq. (2) is infinite at p = p_k, n = n_k
BEHIND_TOLERANCE = 0.05   # fraction of a R_k a record may lie in front of p
MAX_LANES = 1 << 30       # lanes of one splatting kernel launch
FILL_TILES = (16, 64)     # tile sizes (pixels) of the hole-filling estimate
# Plain atomics: on the LLVM backend 'Auto' makes per-thread copies of the
# whole buffer for every splat call (docs/measurements.md, Small images)
SCATTER = dr.ReduceMode.Direct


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

    def accumulated(self, w):
        return w - 1.0 / self.accuracy if self.smooth else w

    def covered(self, buffer: 'SplatBuffer', valid) -> mi.Bool:
        return valid & (buffer.w >= self.coverage)

    def uncovered(self, buffer: 'SplatBuffer', valid) -> mi.Bool:
        """Eq. (10): valid samples that no record reaches yet."""
        return valid & (buffer.w < self.coverage)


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
    def of(gb: GBuffer, sensor: mi.Sensor, grid: SampleGrid) -> 'SplatTarget':
        ntx = (grid.width + TILE - 1) // TILE
        nty = (grid.height + TILE - 1) // TILE
        x, y = grid.pixel_of(dr.arange(mi.UInt32, grid.count))
        tile = (y // TILE) * ntx + x // TILE
        lo = dr.full(mi.Point3f, dr.inf, ntx * nty)
        hi = dr.full(mi.Point3f, -dr.inf, ntx * nty)
        for a in range(3):
            dr.scatter_reduce(dr.ReduceOp.Min, lo[a], gb.p[a], tile, gb.valid)
            dr.scatter_reduce(dr.ReduceOp.Max, hi[a], gb.p[a], tile, gb.valid)
        dr.eval(lo, hi)
        return SplatTarget(gb, sensor, grid, (lo, hi))


class SplatBuffer:
    """Per-sample sums of ``w E'`` (RGB) and of the accumulated weights
    ``w`` (paper, Section 4.1); how weights accumulate is the kind's
    :class:`Weighting`."""

    def __init__(self, count: int):
        self.E = [dr.zeros(mi.Float, count) for _ in range(3)]
        self.w = dr.zeros(mi.Float, count)

    def add(self, sample, w, value, active=True):
        """Scatter-add one contribution per lane: ``w value`` and ``w`` (an
        accumulated weight, :meth:`Weighting.accumulated`) at ``sample``."""
        for c in range(3):
            dr.scatter_reduce(dr.ReduceOp.Add, self.E[c], w * value[c], sample, active,
                              mode=SCATTER)
        dr.scatter_reduce(dr.ReduceOp.Add, self.w, w, sample, active, mode=SCATTER)

    def eval(self):
        dr.eval(*self.E, self.w)
        return self

    def normalized(self) -> mi.Color3f:
        """Eq. (1): weighted sum divided by the sum of weights (zero where no
        record contributes)."""
        inv = dr.select(self.w > 0, dr.rcp(self.w), 0.0)
        return mi.Color3f(self.E[0] * inv, self.E[1] * inv, self.E[2] * inv)

    def filled(self, covered, valid, grid: SampleGrid) -> mi.Color3f:
        """Eq. (1) where records cover a sample (``covered``); elsewhere
        among the ``valid`` samples (a progressive
        frame whose record budget ran out, or a bound on records or passes)
        a hole-filling estimate: the mean of the covered samples in the
        sample's 16 x 16 pixel tile, else in its 64 x 64 tile, else in the
        whole image (zero only when no sample is covered at all)."""
        value = self.normalized()
        hole = valid & ~covered
        if int(dr.count(hole)[0]) == 0:
            return value
        x, y = grid.pixel_of(dr.arange(mi.UInt32, grid.count))
        result, need = mi.Color3f(value), mi.Bool(hole)
        for size in FILL_TILES + (None,):
            if size is None:
                cell, cells = mi.UInt32(0) * x, 1
            else:
                ntx = (grid.width + size - 1) // size
                cell = (y // size) * ntx + x // size
                cells = ntx * ((grid.height + size - 1) // size)
            sums = dr.zeros(mi.Color3f, cells)
            count = dr.zeros(mi.Float, cells)
            dr.scatter_reduce(dr.ReduceOp.Add, sums, value, cell, covered)
            dr.scatter_reduce(dr.ReduceOp.Add, count, 1.0, cell, covered)
            n = dr.gather(mi.Float, count, cell)
            ok = need & (n > 0)
            result = dr.select(ok, dr.gather(mi.Color3f, sums, cell) / dr.maximum(n, 1.0), result)
            need &= ~ok
        return result


# ----------------------------------------------------------------------------
#                      Bounding boxes of the spheres I_k
# ----------------------------------------------------------------------------

def project(sensor: mi.Sensor, p: mi.Point3f):
    """Film position of points ``p`` in pixels relative to the crop window, by
    the sensor's own projection (``Sensor.sample_direction``), and whether
    each lies in front of the near plane (the projection mirrors points
    behind the camera instead of rejecting them)."""
    near = sensor.near_clip() if hasattr(sensor, 'near_clip') else 0.0
    local = sensor.world_transform().inverse() @ p
    in_front = local.z > near
    if sensor.class_name() == 'OrthographicCamera':
        # (no sample_direction: the projection is affine in camera space)
        return _parallel_projection(sensor)(local), in_front
    it = dr.zeros(mi.Interaction3f, dr.width(p))
    it.p = p
    ds, _ = sensor.sample_direction(it, mi.Point2f(0.5))
    return ds.uv, in_front


def _circle_of_confusion(sensor: mi.Sensor, depth: list, plane: float):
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
    radius = mi.Float(0.0)
    for z in depth:
        z = dr.maximum(z, plane)
        radius = dr.maximum(radius, A * dr.abs(z - F) / z / per_pixel)
    return mi.Vector2f(radius + 1.0, radius + 1.0)


def _parallel_projection(sensor: mi.Sensor):
    """The film position (pixels, relative to the crop window) of a
    camera-space point for a parallel projection, from the origins of three
    of the sensor's own rays (sample positions (0, 0), (1, 0), (0, 1))."""
    to_camera = sensor.world_transform().inverse()
    origins = []
    for u in ((0.0, 0.0), (1.0, 0.0), (0.0, 1.0)):
        ray, _ = sensor.sample_ray(0.0, 0.0, mi.ScalarPoint2f(*u), mi.ScalarPoint2f(0.5))
        o = to_camera @ ray.o
        origins.append(np.array([o[0], o[1]], np.float64).ravel())
    M = np.linalg.inv(np.stack([origins[1] - origins[0], origins[2] - origins[0]], 1))
    size = [float(v) for v in sensor.film().crop_size()]
    o0 = origins[0]

    def uv(local):
        dx, dy = local.x - float(o0[0]), local.y - float(o0[1])
        return mi.Point2f((float(M[0, 0]) * dx + float(M[0, 1]) * dy) * size[0],
                          (float(M[1, 0]) * dx + float(M[1, 1]) * dy) * size[1])
    return uv


def project_boxes(records: RecordSet, sensor: mi.Sensor, grid: SampleGrid, accuracy: float):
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
    the whole grid.
    """
    r = accuracy * records.R
    gw, gh = grid.width, grid.height
    shift = mi.ScalarVector2f(grid.crop_offset) - mi.ScalarVector2f(grid.origin)
    lo = mi.Vector2f(dr.inf)
    hi = mi.Vector2f(-dr.inf)
    to_camera = sensor.world_transform().inverse()
    near = sensor.near_clip() if hasattr(sensor, 'near_clip') else 0.0
    plane = max(near, 1e-6) * 1.001          # just in front of the near plane
    corners = [records.p + r * mi.ScalarVector3f([1.0 if c & (1 << a) else -1.0
                                                  for a in range(3)]) for c in range(8)]
    depth = [(to_camera @ c).z for c in corners]
    any_front = mi.Bool(False)

    def include(point, active):
        nonlocal lo, hi
        uv, _ = project(sensor, point)
        uv = uv + shift
        lo = dr.select(active, dr.minimum(lo, uv), lo)
        hi = dr.select(active, dr.maximum(hi, uv), hi)

    for c in range(8):
        front = depth[c] > plane
        any_front |= front
        include(corners[c], front)
    for c in range(8):                       # the 12 edges: corners one bit apart
        for a in range(3):
            d = c | (1 << a)
            if d == c:
                continue
            crosses = (depth[c] > plane) != (depth[d] > plane)
            t = (plane - depth[c]) / dr.select(crosses, depth[d] - depth[c], 1.0)
            include(dr.lerp(corners[c], corners[d], t), crosses)
    blur = _circle_of_confusion(sensor, depth, plane)
    if blur is not None:                     # a thin lens: the pinhole box, widened
        lo, hi = lo - blur, hi + blur
    whole = mi.Bool(sensor.needs_aperture_sample() and blur is None)
    x0 = dr.select(whole, 0, dr.clip(mi.Int32(dr.floor(dr.maximum(lo.x, -2.0))) - 1, 0, gw - 1))
    y0 = dr.select(whole, 0, dr.clip(mi.Int32(dr.floor(dr.maximum(lo.y, -2.0))) - 1, 0, gh - 1))
    x1 = dr.select(whole, gw - 1, dr.clip(mi.Int32(dr.floor(dr.minimum(hi.x, gw + 2.0))) + 1,
                                          -1, gw - 1))
    y1 = dr.select(whole, gh - 1, dr.clip(mi.Int32(dr.floor(dr.minimum(hi.y, gh + 2.0))) + 1,
                                          -1, gh - 1))
    inside = whole | ((hi.x >= -1) & (hi.y >= -1) & (lo.x <= gw + 1) & (lo.y <= gh + 1))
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


def splat(records: RecordSet | None, target: SplatTarget, buffer: SplatBuffer,
          weighting: Weighting) -> int:
    """Accumulate ``records`` into ``buffer`` (in place); return the number of
    (record, sample) pairs in the records' tiles (the work enumerated)."""
    if records is None or len(records) == 0:
        return 0
    K = len(records)
    gb, sensor, grid = target.gb, target.sensor, target.grid
    accuracy = weighting.accuracy
    x0, y0, x1, y1, nonempty = project_boxes(records, sensor, grid, accuracy)
    tx0, ty0 = x0 // TILE, y0 // TILE
    ntx = dr.select(nonempty, x1 // TILE - tx0 + 1, 0)
    nty = dr.select(nonempty, y1 // TILE - ty0 + 1, 0)
    count = mi.UInt32(ntx * nty)
    offsets = dr.prefix_sum(count)  # exclusive
    dr.eval(x0, y0, x1, y1, tx0, ty0, ntx, offsets, count)
    total = int(offsets[K - 1]) + int(count[K - 1])
    if total == 0:
        return 0

    # (record, tile) pairs: owner record by binary search over the offsets
    q = dr.arange(mi.UInt32, total)
    rec = find_owner(offsets, K, q)
    t = q - dr.gather(mi.UInt32, offsets, rec)
    n_x = mi.UInt32(dr.maximum(dr.gather(mi.Int32, ntx, rec), 1))
    t_y = t // n_x
    tile_x = dr.gather(mi.Int32, tx0, rec) + mi.Int32(t - t_y * n_x)
    tile_y = dr.gather(mi.Int32, ty0, rec) + mi.Int32(t_y)
    # Tile culling: keep the pairs whose sphere reaches the bounding box of
    # the tile's visible points (depth complexity: most of a record's box
    # shows surfaces far in front of or behind its sphere)
    keep = _sphere_meets_tile(records, rec, tile_x, tile_y, target.tiles,
                              (grid.width + TILE - 1) // TILE, accuracy)
    kept = dr.compress(keep)
    rec, tile_x, tile_y = [dr.gather(type(v), v, kept) for v in (rec, tile_x, tile_y)]
    dr.eval(rec, tile_x, tile_y)
    total = dr.width(kept)
    if total == 0:
        return 0

    per_pair = TILE * TILE * grid.spp
    pairs_per_launch = max(1, MAX_LANES // TILE)
    for start in range(0, total, pairs_per_launch):
        n_pairs = min(pairs_per_launch, total - start)
        _splat_lanes(records, gb, grid, weighting, buffer, rec, tile_x, tile_y,
                     (x0, y0, x1, y1), start, n_pairs)
    buffer.eval()
    return total * per_pair


def _sphere_meets_tile(records, rec, tile_x, tile_y, bounds, ntx, accuracy):
    """Whether record ``rec``'s sphere of influence (radius a R) reaches the
    bounding box of tile (tile_x, tile_y)."""
    lo, hi = bounds
    tile = mi.UInt32(tile_y) * ntx + mi.UInt32(tile_x)
    t_lo = dr.gather(mi.Point3f, lo, tile)
    t_hi = dr.gather(mi.Point3f, hi, tile)
    pk = dr.gather(mi.Point3f, records.p, rec)
    r = accuracy * dr.gather(mi.Float, records.R, rec)
    nearest = dr.clip(pk, t_lo, t_hi)
    return (t_lo.x <= t_hi.x) & (dr.squared_norm(nearest - pk) <= dr.square(r))


@dr.syntax
def find_owner(offsets, count: int, q):
    """The last index i < ``count`` with ``offsets[i] <= q`` (offsets
    non-decreasing from 0): which record an expanded lane belongs to.  A
    symbolic loop with the bound as an opaque value, so a growing cache
    (``count``) reuses the compiled kernel (``dr.binary_search`` unrolls
    log2(count) steps with literal bounds)."""
    lo = mi.UInt32(0)
    hi = dr.opaque(mi.UInt32, count) + 0 * q
    while hi - lo > 1:
        mid = (lo + hi) >> 1
        ok = dr.gather(mi.UInt32, offsets, mid) <= q
        lo = dr.select(ok, mid, lo)
        hi = dr.select(ok, hi, mid)
    return lo


@dr.syntax
def _splat_lanes(records, gb, grid, weighting, buffer, rec, tile_x, tile_y, box,
                 start, n_pairs):
    """One lane per (record, tile, pixel column): the record is read once, then
    the lane walks down the column's rows inside the box, and the samples of
    each pixel, accumulating every sample that passes Eq. (3)."""
    # (plain values in the symbolic loop: Dr.Jit would treat the dataclass
    # as loop state)
    spp, accuracy, accumulate = grid.spp, weighting.accuracy, weighting.accumulated
    kappa = weighting.normal_weight
    lane = dr.arange(mi.UInt32, n_pairs * TILE)
    pair_local = lane // TILE
    pair = pair_local + dr.opaque(mi.UInt32, start)
    k = dr.gather(mi.UInt32, rec, pair)
    px = dr.gather(mi.Int32, tile_x, pair) * TILE + mi.Int32(lane - pair_local * TILE)
    y_tile = dr.gather(mi.Int32, tile_y, pair) * TILE
    x0, y0, x1, y1 = [dr.gather(mi.Int32, b, k) for b in box]
    column = (px >= x0) & (px <= x1)
    row0 = dr.maximum(y0, y_tile)
    rows = dr.select(column, dr.minimum(y1, y_tile + (TILE - 1)) - row0 + 1, 0)

    pk = dr.gather(mi.Point3f, records.p, k, column)
    nk = dr.gather(mi.Vector3f, records.n, k, column)
    Rk = dr.gather(mi.Float, records.R, k, column)
    Ek = dr.gather(mi.Color3f, records.E, k, column)
    grad_r = dr.gather(mi.Matrix3f, records.grad_r, k, column)
    grad_t = dr.gather(mi.Matrix3f, records.grad_t, k, column)
    within_sector = sector_test(records.near, nk)   # (the record's axes, once per lane)

    width = grid.width
    count = mi.UInt32(dr.maximum(rows, 0)) * spp
    i = mi.UInt32(0)
    while i < count:
        row = i // spp if spp > 1 else i
        py = row0 + mi.Int32(row)
        sample = mi.UInt32(py * width + px) * spp + (i - row * spp)
        active = dr.gather(mi.Bool, gb.valid, sample)
        p = dr.gather(mi.Point3f, gb.p, sample, active)
        n = dr.gather(mi.Vector3f, gb.n, sample, active)
        w = record_weight(p, n, pk, nk, Rk, kappa)                  # Eq. (2)
        active &= contributes(w, p, n, pk, nk, Rk, accuracy)        # Eq. (3)
        active &= within_sector(p, pk, k, active)                   # (sector_bound)
        E = extrapolate(Ek, grad_r, grad_t, p, n, pk, nk)           # Eq. (8)
        buffer.add(sample, accumulate(w), E, active)
        i += 1
