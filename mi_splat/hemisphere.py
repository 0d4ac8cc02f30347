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

from . import jit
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
    when given, fixes the records' radii instead of the rule of their rays
    (recomputing a cache with more rays at the same
    records, as the error budget does)."""
    p: mi.Point3f
    n: mi.Vector3f
    ng: mi.Vector3f
    footprint: mi.Float
    R: mi.Float | None = None
    # the points as ``make(index[:count])`` of an evaluated ``index`` (samples
    # of a G-buffer), so that :meth:`take` gathers from evaluated arrays only;
    # ``index`` may be longer than ``count`` (a width-1 array would be a
    # scalar in the kernels that read it, and compile kernels of its own)
    make: object = None
    index: object = None
    count: int | None = None
    pad: int = 0        # trailing points computed only to keep arrays two wide

    def __len__(self) -> int:
        return self.count if self.count is not None else dr.width(self.p)

    def at(self, index) -> 'RecordPoints':
        """The points ``index``."""
        if self.make is not None:
            return self.take(index)
        return RecordPoints(*[None if v is None else dr.gather(type(v), v, index) for v in
                              (self.p, self.n, self.ng, self.footprint, self.R)])

    def take(self, index) -> 'RecordPoints':
        """The points ``index`` inside a kernel: from their sources where
        they are made from some (a gather from an unevaluated array would
        first evaluate it in a kernel of its own)."""
        if self.make is None:
            return self.at(index)
        out = self.make(dr.gather(mi.UInt32, self.index, index))
        out.make, out.index, out.count, out.pad = None, None, None, 0
        return out

    def own(self) -> 'RecordPoints':
        """The points, one per lane of a kernel of ``len(self)`` lanes
        (fields given as one value for all are broadcast)."""
        K = len(self)
        if self.make is None and all(v is None or dr.width(v) == K for v in
                                     (self.p, self.n, self.ng, self.footprint, self.R)):
            return self
        return self.take(dr.arange(mi.UInt32, K))

    def __post_init__(self):
        if self.count is None and self.make is None:
            self.count = max(dr.width(v) for v in (self.p, self.n, self.ng, self.footprint)
                             if v is not None)


# Irradiance records' R_k in units of their Hessian length sqrt(2 E / lambda)
# (the ``hessian_scale`` setting's default: docs/decisions/radius-rules.md)
HESSIAN_SCALE = 2.5


@dataclass(frozen=True)
class RecordSettings:
    """How records are computed (the accuracy belongs to each kind of
    record, :mod:`mi_splat.kinds`)."""
    strat: Stratification
    min_radius: float      # bounds on the splat radius a R_k, in pixels (min_radius
    max_radius: float      # 'auto' is resolved per film by the integrator)
    extra_bounces: int = 0  # bounces beyond the first (max_depth - 3)
    max_lanes: int = 1 << 22  # lanes of one hemisphere wavefront
    grazing_bound: float = 0.0  # R_k <= this x the nearest hit below 45 degrees (0: none)
    sector_bound: float = 0.0   # the same per azimuth sector, after the clamps (0: none)
    hessian_scale: float = HESSIAN_SCALE  # irradiance records' R_k in Hessian lengths


def chunked(points, settings, kind, compute, seed: int, counters=None, tag: str = ''):
    """Records of either kind over chunks of at most ``settings.max_lanes``
    hemisphere samples: ``compute(sub_points, chunk_seed, counters)`` gives
    a chunk's records (unevaluated) and the shadow rays each hit casts.
    Returns the joined records and the rays: with ``counters``
    (:class:`mi_splat.jit.Counters`) the hemisphere rays only, the hits
    counted there (``<tag>_hits``); without, the records evaluated and their
    hits' rays read at once."""
    own = counters is None
    counters = counters or jit.Counters()
    K = len(points)
    chunk = max(1, settings.max_lanes // settings.strat.count)
    subs = [points] if K <= chunk or points.pad else [
        points.at(dr.arange(mi.UInt32, min(K, start + chunk) - start) + jit.one(mi.UInt32, start))
        for start in range(0, K, chunk)]
    parts, rays, per_hit = [], 0, 0
    for c, sub in enumerate(subs):
        rec, per_hit = compute(sub, seed * 7919 + c, counters)
        parts.append(rec)
        rays += (len(sub) - sub.pad) * settings.strat.count
    records = parts[0] if len(parts) == 1 else kind.concat(parts)
    if own:
        records.eval()
        rays += counters.read()[f'{tag}_hits'] * per_hit
    return records, rays


# TEA rounds of the jitter hash.  4 rounds over consecutive cell indices
# leave a visible correlation: radiance records' relMSE on the glossy Cornell
# box (256^2, 16 spp, 10 seeds) 9.45e-4 with 4, 9.15e-4 with 8 (NumPy's
# generator: 9.18e-4; 16 rounds: 9.16e-4); irradiance records 1% lower on the
# Cornell box and the sun-and-sky Sponza for under 2% more time
JITTER_ROUNDS = 8


def jitter(cell_index, seed):
    """Deterministic stratification jitter of one hemisphere sample (a hash of
    its index), so the reduction can re-derive the sample's direction."""
    return mi.Point2f(mi.sample_tea_float32(cell_index, seed, JITTER_ROUNDS),
                      mi.sample_tea_float32(cell_index, seed ^ 0x9E3779B9, JITTER_ROUNDS))


def cell_direction(j, k, u, M, N):
    """Local direction of the jittered sample in cell (j, k): cosine-distributed,
    ``sin^2 theta = (j + u_x) / M``, ``phi = 2 pi (k + u_y) / N``."""
    sin2 = (mi.Float(j) + u.x) / M
    sin_t, cos_t = dr.safe_sqrt(sin2), dr.safe_sqrt(1.0 - sin2)
    sin_p, cos_p = dr.sincos(dr.two_pi * (mi.Float(k) + u.y) / N)
    return sin_t, cos_t, sin_p, cos_p


def trace(scene, routing, points, settings, seed, jitter, path_integrator, uniform=False):
    """Cast the stratified hemisphere rays of a chunk of records.

    Sample (record, j, k) lives at lane ``record * S + j * N + k``; ``jitter``
    maps a lane to its jitter in the cell.  Cells have equal projected solid
    angle (cosine-distributed samples) or, with ``uniform``, equal solid angle
    (``cos(theta) in [1 - (j+1)/M, 1 - j/M]``).  Returns the incident radiance
    ``L``, the hit distance ``r`` (inf for escaped rays), both evaluated, and
    the shadow rays each hit casts.  The strata's sizes are kernel inputs
    (``hemisphere_samples`` compiles nothing new)."""
    M, N = settings.strat.M, settings.strat.N
    K = len(points)
    nv = jit.values(mi.UInt32, M=M, N=N)
    Md, Nd = dr.maximum(nv.M, 1), dr.maximum(nv.N, 1)
    lane = dr.arange(mi.UInt32, K * M * N)
    rec, cell = jit.Divisor(M * N).divmod(lane)
    j, k = jit.Divisor(N).divmod(cell)
    at = points.take(rec)
    frame = mi.Frame3f(at.n)
    it = dr.zeros(mi.Interaction3f, K * M * N)
    it.p = at.p
    it.n = at.ng
    u = jitter(lane, cell)
    Mf, Nf = mi.Float(Md), mi.Float(Nd)
    sin_t, cos_t, sin_p, cos_p = cell_direction(j, k, u, Mf, Nf)
    if uniform:
        cos_t = 1.0 - (mi.Float(j) + u.x) / Mf
        sin_t = dr.safe_sqrt(1.0 - cos_t * cos_t)
    d = frame.to_world(mi.Vector3f(sin_t * cos_p, sin_t * sin_p, cos_t))

    # (beyond one bounce Mitsuba's path integrator reads Mitsuba's own sampler)
    if settings.extra_bounces > 0:
        sampler = mi.load_dict({'type': 'independent'})
        sampler.seed(jit.one(mi.UInt32, seed & 0xFFFFFFFF), K * M * N)
    else:
        sampler = LaneSampler(seed, K * M * N)
    L, r, hit = cached_incident(scene, routing, sampler, it.spawn_ray(d),
                                settings.extra_bounces, path_integrator, None)
    L = mi.Color3f(L)
    dr.eval(L, r)
    return L, r, hit_rays(routing) + settings.extra_bounces


class LaneSampler:
    """The random numbers of Mitsuba's ``independent`` sampler seeded with
    ``seed`` over ``width`` lanes (the same PCG32 streams, bit for bit),
    without its state in memory: seeded inside the kernel that draws from it
    (Mitsuba's ``seed`` fills three arrays, a launch each, and takes its seed
    as an opaque value, another).  It has what the next-event estimates of
    record rays draw: ``next_1d`` and ``next_2d``."""

    def __init__(self, seed, width: int):
        seed = jit.one(mi.UInt32, seed & 0xFFFFFFFF) if isinstance(seed, int) else seed
        v0, v1 = mi.sample_tea_32(seed, dr.arange(mi.UInt32, width))
        self.rng = mi.PCG32()
        self.rng.seed(mi.UInt64(v0), mi.UInt64(v1))

    def next_1d(self, active=True) -> mi.Float:
        return self.rng.next_float32(mi.Bool(active))

    def next_2d(self, active=True) -> mi.Point2f:
        a = self.next_1d(active)
        return mi.Point2f(a, self.next_1d(active))


# |grad_t E| R_k <= GRADIENT_LIMIT E: a record's translational extrapolation
# changes it by at most GRADIENT_LIMIT a within its reach.  Without a limit
# the noisy gradients near contacts extrapolate records below zero (the
# sun-and-sky Sponza's net relMSE 2.4x); 2 rather than 1 lowers the net relMSE
# by 3-4% on both Sponzas and Sibenik over four seeds and keeps the Cornell
# boxes' (docs/measurements.md, "The gradient limit").  Both kinds of record
# (a radiance record's constant coefficient stands for the irradiance).
GRADIENT_LIMIT = 2.0
# The p-norm that stands in for the nearest of a record's grazing hits
# (settings.grazing_bound): (sum r^-p)^(-1/p) over the rays below 45 degrees'
# elevation, at most the nearest hit's distance, within n^(-1/p) of it for
# n hits as near; the terms are capped so that float32 cannot overflow
GRAZING_P = 8.0
GRAZING_CAP = 1e30


def grazing_term(r):
    """A grazing hit's term of the soft minimum (0 for an escaped ray)."""
    return dr.minimum(dr.power(dr.rcp(r), GRAZING_P), GRAZING_CAP)


def soft_nearest(sum_rp):
    """(sum r^-GRAZING_P)^(-1 / GRAZING_P): the soft minimum of the grazing
    hits' distances (inf where there are none)."""
    return dr.select(sum_rp > 0, dr.power(dr.maximum(sum_rp, 1e-30), -1.0 / GRAZING_P), dr.inf)


def harmonic_mean(inv_r_sum, count):
    """Ward's (1988) harmonic mean distance ``count / sum 1/r`` of a record's
    rays (escaped rays count 1/r = 0; none hit: inf): radiance records' R_k."""
    return dr.select(inv_r_sum > 0, jit.one(mi.Float, float(count)) / inv_r_sum, dr.inf)


def record_radius(R, grazing_sum, points, settings, accuracy, counters, live, tag,
                  grazing=True):
    """R_k of records of either kind from their rule's radius ``R``
    (irradiance records: their Hessian length; radiance records: the
    harmonic mean distance, :func:`harmonic_mean`), at most ``grazing_bound``
    times the soft nearest of the hits below 45 degrees' elevation
    (``grazing_sum``: the sum of their :func:`grazing_term`), so that an
    open floor's record stops short of the contact lines it hardly sees,
    then clamped to the screen-space bounds (the clamps counted in
    ``counters`` as ``<tag>_clamped_min`` / ``_max`` where ``live``)."""
    v = jit.values(mi.Float, grazing=settings.grazing_bound, accuracy=accuracy)
    if settings.grazing_bound > 0 and grazing:
        R = dr.minimum(R, v.grazing * soft_nearest(grazing_sum))
    if points.R is None and counters is not None:
        lo, hi = radius_bounds(points, settings, v.accuracy)
        counters.add(f'{tag}_clamped_min', 1, live & (R <= lo * 1.0001))
        counters.add(f'{tag}_clamped_max', 1, live & (R >= hi * 0.9999))
    return clamp_radius(R, points, settings, v.accuracy)


def gradient_scale(norm, R, value, limit=GRADIENT_LIMIT):
    """The factor that keeps a gradient of size ``norm`` within the limit
    ``norm R <= limit value`` (1 where it is)."""
    limit = jit.one(mi.Float, limit)
    return dr.minimum(1.0, limit * dr.maximum(value, 0.0) / dr.maximum(norm * R, 1e-20))


def radius_bounds(points, settings, accuracy):
    """The bounds on R_k at ``points`` that keep the splat radius a R_k
    within [min_radius, max_radius] pixels (kernel inputs: a new film size,
    whose 'auto' radius differs, or accuracy compiles nothing)."""
    v = jit.values(mi.Float, lo=settings.min_radius, hi=settings.max_radius)
    scale = points.footprint / (accuracy if not isinstance(accuracy, (int, float))
                                else jit.one(mi.Float, accuracy))
    return v.lo * scale, v.hi * scale


def clamp_radius(R, points, settings, accuracy):
    """Clamp ``R`` so that the splat radius a R lies within [min, max] pixels
    (or the radii ``points`` fix)."""
    if points.R is not None:
        return mi.Float(points.R)
    return dr.clip(R, *radius_bounds(points, settings, accuracy))


