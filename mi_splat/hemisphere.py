"""Hemisphere sampling shared by both kinds of record.

For each new record the hemisphere above ``p_k`` is split into ``M`` x ``N``
cells (Ward and Heckbert 1992): of equal projected solid angle for
irradiance records, cell (j, k) spanning ``sin^2(theta) in [j/M, (j+1)/M]``
and ``phi in [2 pi k/N, 2 pi (k+1)/N]`` with one jittered, cosine-distributed
ray each; of equal solid angle for radiance records.  :func:`trace` casts
a chunk of records' rays in one wavefront and returns the radiance each
brings (:func:`mi_splat.transport.cached_incident`) and its hit distance;
:mod:`mi_splat.irradiance_records` and :mod:`mi_splat.radiance_records` turn
them into records.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import drjit as dr
import mitsuba as mi

from .direct import hit_rays
from .transport import cached_incident


@dataclass(frozen=True)
class Stratification:
    """``M`` elevation x ``N = 2 M`` azimuth cells, one sample each."""
    M: int
    N: int

    @property
    def count(self) -> int:
        return self.M * self.N

    @staticmethod
    def of(samples: int) -> 'Stratification':
        m = max(2, int(round(math.sqrt(samples / 2.0))))
        return Stratification(m, 2 * m)


@dataclass
class RecordPoints:
    """Where records are to be computed: position, shading normal, geometric
    normal (for ray offsets) and the pixel footprint at that point; ``R``,
    when given, fixes the records' radii instead of the harmonic-mean
    distance of their rays (recomputing a cache with more rays at the same
    records, as the error budget does)."""
    p: mi.Point3f
    n: mi.Vector3f
    ng: mi.Vector3f
    footprint: mi.Float
    R: mi.Float | None = None

    def at(self, index) -> 'RecordPoints':
        """The points ``index``."""
        return RecordPoints(*[None if v is None else dr.gather(type(v), v, index) for v in
                              (self.p, self.n, self.ng, self.footprint, self.R)])


@dataclass(frozen=True)
class RecordSettings:
    """How records are computed (the accuracy belongs to each kind of
    record, :mod:`mi_splat.kinds`)."""
    strat: Stratification
    min_radius: float      # bounds on the splat radius a R_k, in pixels (min_radius
    max_radius: float      # 'auto' is resolved per film by the integrator)
    extra_bounces: int = 0  # bounces beyond the first (max_depth - 3)
    radius: str = 'harmonic'  # how irradiance records' R_k comes from their rays
    max_lanes: int = 1 << 22  # lanes of one hemisphere wavefront
    refine: float = 0.0     # relative standard error that earns a record a second set of rays
    grazing_bound: float = 0.0  # R_k <= this x the nearest hit below 45 degrees (0: none)
    sector_bound: float = 0.0   # the same per azimuth sector, after the clamps (0: none)


def chunked(points, settings, kind, compute):
    """Run ``compute(sub_points, chunk_index)`` over chunks of at most
    ``settings.max_lanes`` hemisphere samples and join the results."""
    K = dr.width(points.p)
    chunk = max(1, settings.max_lanes // settings.strat.count)
    parts, rays = [], 0
    for c, start in enumerate(range(0, K, chunk)):
        index = dr.arange(mi.UInt32, min(K, start + chunk) - start) + dr.opaque(mi.UInt32, start)
        rec, r = compute(points.at(index), c)
        parts.append(rec)
        rays += r
    return kind.concat(parts), rays


def jitter(cell_index, seed):
    """Deterministic stratification jitter of one hemisphere sample (a hash of
    its index), so the reduction can re-derive the sample's direction."""
    return mi.Point2f(mi.sample_tea_float32(cell_index, seed, 4),
                      mi.sample_tea_float32(cell_index, seed ^ 0x9E3779B9, 4))


def cell_direction(j, k, u, M, N):
    """Local direction of the jittered sample in cell (j, k): cosine-distributed,
    ``sin^2 theta = (j + u_x) / M``, ``phi = 2 pi (k + u_y) / N``."""
    sin2 = (mi.Float(j) + u.x) / M
    sin_t, cos_t = dr.safe_sqrt(sin2), dr.safe_sqrt(1.0 - sin2)
    sin_p, cos_p = dr.sincos(dr.two_pi * (mi.Float(k) + u.y) / N)
    return sin_t, cos_t, sin_p, cos_p


def trace(scene, routing, points, settings, seed, jitter, path_integrator, uniform=False,
          lookup=None):
    """Cast the stratified hemisphere rays of a chunk of records.

    Sample (record, j, k) lives at lane ``record * S + j * N + k``; ``jitter``
    maps a lane to its jitter in the cell.  Cells have equal projected solid
    angle (cosine-distributed samples) or, with ``uniform``, equal solid angle
    (``cos(theta) in [1 - (j+1)/M, 1 - j/M]``).  Returns the incident radiance
    ``L``, the hit distance ``r`` (inf for escaped rays), both evaluated, and
    the number of rays cast."""
    M, N = settings.strat.M, settings.strat.N
    S = M * N
    K = dr.width(points.p)
    sampler = mi.load_dict({'type': 'independent'})
    sampler.seed(dr.opaque(mi.UInt32, seed & 0xFFFFFFFF), K * S)
    lane = dr.arange(mi.UInt32, K * S)
    rec = lane // S
    cell = lane - rec * S
    j = cell // N
    k = cell - j * N
    frame = mi.Frame3f(dr.gather(mi.Vector3f, points.n, rec))
    it = dr.zeros(mi.Interaction3f, K * S)
    it.p = dr.gather(mi.Point3f, points.p, rec)
    it.n = dr.gather(mi.Vector3f, points.ng, rec)
    u = jitter(lane, cell)
    sin_t, cos_t, sin_p, cos_p = cell_direction(j, k, u, M, N)
    if uniform:
        cos_t = 1.0 - (mi.Float(j) + u.x) / M
        sin_t = dr.safe_sqrt(1.0 - cos_t * cos_t)
    d = frame.to_world(mi.Vector3f(sin_t * cos_p, sin_t * sin_p, cos_t))

    # (with a ``lookup``, the cache serves the hits' light beyond one bounce:
    # multibounce='cache')
    L, r, hit = cached_incident(scene, routing, sampler, it.spawn_ray(d),
                                settings.extra_bounces, path_integrator, lookup)
    L = mi.Color3f(L)
    dr.eval(L, r)
    hits = int(dr.count(dr.isfinite(r))[0])   # (r is evaluated; hit is not)
    return L, r, K * S + hits * (hit_rays(routing) + settings.extra_bounces)


def radius_bounds(points, settings, accuracy):
    """The bounds on R_k at ``points`` that keep the splat radius a R_k
    within [min_radius, max_radius] pixels."""
    scale = points.footprint / accuracy
    return settings.min_radius * scale, settings.max_radius * scale


def clamp_radius(R, points, settings, accuracy):
    """Clamp ``R`` so that the splat radius a R lies within [min, max] pixels
    (or the radii ``points`` fix)."""
    if points.R is not None:
        return mi.Float(points.R)
    return dr.clip(R, *radius_bounds(points, settings, accuracy))


