"""Irradiance records: first-bounce irradiance, harmonic-mean distance and
gradients from stratified cosine-distributed hemisphere rays.

The radiance a sample brings is the *direct* light reflected at its hit
point (next-event estimation): the record then holds first-bounce indirect
irradiance.  The emission of *cached* emitters seen by a sample (the
environment where it escapes, see :mod:`mi_splat.lights`) is added: the
direct-light stage leaves those emitters to the records.  Other emission at
the hit is not counted: direct lighting accounts for it.

From the same samples come the harmonic-mean distance ``R_k`` and the
rotational and translational gradients (Ward and Heckbert 1992), so that
Eq. (8) can extrapolate a record to nearby points.  Per chunk of records,
one wavefront of ``K * M * N`` lanes traces the rays; then one lane per
(record, azimuth column) walks up its column and sums the irradiance and
gradient terms in registers (:func:`_reduce_columns`).
"""

from __future__ import annotations

import math

import drjit as dr
import mitsuba as mi

from .hemisphere import (RecordPoints, RecordSettings, cell_direction, chunked, clamp_radius,
                         jitter, trace)
from .lights import LightRouting
from .records import SECTORS, RecordSet


def _frame_vector(frame: mi.Frame3f, x, y, z=0.0) -> mi.Vector3f:
    return frame.to_world(mi.Vector3f(x, y, z))


def _outer(color: mi.Color3f, v: mi.Vector3f) -> mi.Matrix3f:
    """The matrix whose row c is ``color[c] * v`` (a gradient per channel)."""
    return mi.Matrix3f(color[0] * v.x, color[0] * v.y, color[0] * v.z,
                       color[1] * v.x, color[1] * v.y, color[1] * v.z,
                       color[2] * v.x, color[2] * v.y, color[2] * v.z)


def compute_records(scene: mi.Scene, points: RecordPoints, settings: RecordSettings,
                    accuracy: float, seed: int, path_integrator=None,
                    routing: LightRouting | None = None, lookup=None):
    """Compute one irradiance record per entry of ``points``.

    Returns ``(RecordSet, rays)`` where ``rays`` counts the rays cast
    (hemisphere rays plus shadow rays of the hits, plus path rays of extra
    bounces as a lower bound).  ``seed`` must differ between calls that
    should be independent; ``accuracy`` bounds the radii (the splat radius
    ``accuracy R_k`` lies within the settings' pixel bounds).  ``routing``
    says which emitters the records gather (default: ``LightRouting(scene)``,
    the plugin's ``'auto'``).
    """
    routing = routing or LightRouting(scene)
    return chunked(points, settings, RecordSet, lambda sub, c: _compute_chunk(
        scene, routing, sub, settings, accuracy, seed * 7919 + c, path_integrator, lookup))


# Of the per-record sums of _reduce_columns: those that add up over two sets
# of rays (E, sum of 1/r, sum of L / r^2, sum of squared differences, the
# sums over rings of 1/r and of r^-GRAZING_P); the
# others (the gradients) are estimates in their own right, averaged.
ADDED = (0, 1, 2, 3, 22, 23, 24, 25)

# |grad_t E| R_k <= GRADIENT_LIMIT E: a record's translational extrapolation
# changes it by at most GRADIENT_LIMIT a within its reach.  Without a limit
# the noisy gradients near contacts extrapolate records below zero (the
# sun-and-sky Sponza's net relMSE 2.4x); 2 rather than 1 lowers the net relMSE
# by 3-4% on both Sponzas and Sibenik over four seeds and keeps the Cornell
# boxes' (docs/measurements.md, "The gradient limit").
GRADIENT_LIMIT = 2.0
# The p-norm that stands in for the nearest of a record's grazing hits
# (settings.grazing_bound): (sum r^-p)^(-1/p) over the rays below 45 degrees'
# elevation, at most the nearest hit's distance, within n^(-1/p) of it for
# n hits as near; the terms are capped so that float32 cannot overflow
GRAZING_P = 8.0
GRAZING_CAP = 1e30


def _sums(scene, routing, points, settings, seed, path_integrator, lookup):
    """One stratified set of hemisphere rays per record of ``points``,
    reduced to the per-record sums of :func:`_reduce_columns`; per record
    and azimuth sector (``settings.sector_bound``; else ``None``), the sums
    of r^-GRAZING_P over its columns' grazing rings (``SECTORS`` entries per
    record); and the rays."""
    M, N = settings.strat.M, settings.strat.N
    seed_u = dr.opaque(mi.UInt32, seed & 0xFFFFFFFF)
    L, r, rays = trace(scene, routing, points, settings, seed,
                       lambda lane, cell: jitter(lane, seed_u), path_integrator, lookup=lookup)
    sums = _reduce_columns(points, L, r, M, N, seed_u)
    dr.eval(*sums)
    sectors = None
    if settings.sector_bound > 0:
        # column k spans azimuths [2 pi k, 2 pi (k + 1)) / N: with N >=
        # SECTORS it lies in sector k SECTORS / N; with fewer columns each
        # sector takes the column its centre lies in
        if N >= SECTORS:
            lane = dr.arange(mi.UInt32, dr.width(sums[25]))
            rec = lane // N
            k = lane - rec * N
            sectors = dr.zeros(mi.Float, dr.width(points.p) * SECTORS)
            dr.scatter_reduce(dr.ReduceOp.Add, sectors, sums[25],
                              rec * SECTORS + k * SECTORS // N)
        else:
            lane = dr.arange(mi.UInt32, dr.width(points.p) * SECTORS)
            rec = lane // SECTORS
            i = lane - rec * SECTORS
            sectors = dr.gather(mi.Float, sums[25], rec * N + (2 * i + 1) * N // (2 * SECTORS))
    # per record: sum the N columns of each
    sums = [dr.block_sum(v, N) for v in sums]
    dr.eval(*sums, sectors)
    return sums, sectors, rays


def _luminance(r, g, b):
    """Rec. 709 luminance of (sums of) RGB values."""
    return 0.2126 * r + 0.7152 * g + 0.0722 * b


def relative_error(sums, count, M):
    """The relative standard error of a record's irradiance (luminance) from
    its sums over ``count`` stratified rays, ``M`` rings: the variance
    within a cell is estimated from the squared differences between
    neighbouring cells of a column, E[(L_j - L_{j-1})^2] / 2 (which the
    light's smooth change across the hemisphere raises only to second
    order, unlike the variance over the whole hemisphere), and the mean of
    ``count`` cells has 1 / count of it."""
    lum = _luminance(sums[0], sums[1], sums[2])
    mean = lum / count
    var_cell = sums[23] / (2.0 * count * (M - 1) / M)
    return dr.select(mean > 0, dr.sqrt(var_cell / count) / dr.maximum(mean, 1e-30), 0.0)


def _compute_chunk(scene, routing, points, settings, accuracy, seed, path_integrator,
                   lookup=None):
    S = settings.strat.count
    sums, sectors, rays = _sums(scene, routing, points, settings, seed, path_integrator, lookup)
    count = dr.full(mi.Float, S, dr.width(points.p))
    if settings.refine > 0:
        # Records whose irradiance is noisier than ``refine`` (a small bright
        # source seen by a few rays) get a second, independent set of rays
        again = dr.compress(relative_error(sums, S, settings.strat.M) > settings.refine)
        if dr.width(again):
            more, more_sectors, r2 = _sums(scene, routing, points.at(again), settings,
                                           seed ^ 0x5BD1E995, path_integrator, lookup)
            for i in range(len(sums)):
                both = dr.gather(mi.Float, sums[i], again) + more[i]
                dr.scatter(sums[i], both if i in ADDED else 0.5 * both, again)
            if sectors is not None:
                block = dr.repeat(again, SECTORS) * SECTORS + \
                    dr.tile(dr.arange(mi.UInt32, SECTORS), dr.width(again))
                dr.scatter(sectors, dr.gather(mi.Float, sectors, block) + more_sectors, block)
            dr.scatter(count, 2.0 * S, again)
            dr.eval(*sums, sectors, count)
            rays += r2

    # --------------------------- Record fields ---------------------------
    E = mi.Color3f(sums[0], sums[1], sums[2]) * (dr.pi / count)
    inv_r_sum = sums[3]
    if settings.radius == 'radiance':
        # sqrt(E / K), K = sum L / r^2 (luminance): the distance at which a
        # change of the irradiance reaches its own size, from the light the
        # nearby surfaces actually send; the harmonic mean for uniform light
        lum = _luminance(sums[0], sums[1], sums[2])
        K = sums[22]
        R = dr.select((K > 0) & (lum > 0), dr.sqrt(lum / dr.maximum(K, 1e-30)), dr.inf)
        R = dr.select((lum <= 0) & (inv_r_sum > 0), count / inv_r_sum, R)   # (no light)
    elif settings.radius == 'hemicube':
        # the harmonic mean over the rings a rasterized hemisphere sees
        # (the paper's 64 x 64 hemisphere misses sin^2 theta > 0.8)
        seen = count * (_seen_rings(settings.strat.M) / settings.strat.M)
        R = dr.select(sums[24] > 0, seen / sums[24], dr.inf)
    else:
        R = dr.select(inv_r_sum > 0, count / inv_r_sum, dr.inf)   # harmonic mean distance
    if settings.grazing_bound > 0:
        # R_k <= grazing_bound x the nearest surface the record sees at
        # grazing angles: an open-floor record's sphere (a R_k) stops short
        # of the contact lines around it, which its harmonic mean hardly sees
        R = dr.minimum(R, settings.grazing_bound * _soft_nearest(sums[25]))
    R = clamp_radius(R, points, settings, accuracy)
    near = None
    if sectors is not None:
        # the reach toward each azimuth sector, after the screen-space
        # clamps: min_radius does not carry a record past a ledge, a step or
        # a wall foot it saw there (splat.sector_test)
        near = settings.sector_bound * _soft_nearest(sectors)
    grad_r = mi.Matrix3f(*sums[4:13])
    grad_t = mi.Matrix3f(*sums[13:22])
    # Limit the translational gradient: |grad_t,c| R <= GRADIENT_LIMIT E_c,
    # so that Eq. (8) changes a record by at most a fraction
    # GRADIENT_LIMIT a of its value within its reach a R_k (Eq. 3)
    rows = []
    for c in range(3):
        g = mi.Vector3f(grad_t[c][0], grad_t[c][1], grad_t[c][2])
        scale = dr.minimum(1.0, GRADIENT_LIMIT * E[c] / dr.maximum(dr.norm(g) * R, 1e-20))
        rows += [g.x * scale, g.y * scale, g.z * scale]
    grad_t = mi.Matrix3f(*rows)

    records = RecordSet(p=mi.Point3f(points.p), n=mi.Vector3f(points.n), E=E, R=R,
                        grad_r=grad_r, grad_t=grad_t, near=near).eval()
    return records, rays


def _ring_tan(j, M):
    """The mean of tan(theta) over ring j of M cosine-distributed rings
    (sin^2 theta uniform in [j / M, (j + 1) / M]): M (F((j + 1) / M) - F(j / M)),
    F(s) = asin(sqrt(s)) - sqrt(s (1 - s)), finite in the last ring too."""
    def F(s):
        s = dr.clip(s, 0.0, 1.0)
        return dr.asin(dr.sqrt(s)) - dr.safe_sqrt(s * (1.0 - s))
    return M * (F((j + 1.0) / M) - F(j / M))


def _soft_nearest(sum_rp):
    """(sum r^-GRAZING_P)^(-1 / GRAZING_P): the soft minimum of the grazing
    hits' distances (inf where there are none)."""
    return dr.select(sum_rp > 0, dr.power(dr.maximum(sum_rp, 1e-30), -1.0 / GRAZING_P), dr.inf)


def _seen_rings(M):
    """The rings j with sin^2 theta <= 0.8 (a rasterized hemisphere's view)."""
    return max(1, int(math.floor(0.8 * M + 1e-6)))


@dr.syntax
def _reduce_columns(points, L, r, M, N, seed_u):
    """Per-column sums of a chunk's samples: irradiance, inverse distances,
    rotational and translational gradient terms.

    One lane per (record, azimuth column k) walks up the column j = 0..M-1,
    so cell (j-1, k) is the previous iteration's value and only cell (j, k-1)
    needs a gather; the sums stay in registers.  Returns 26 arrays of K * N
    entries: E (3), sum of 1/r (1), grad_r (9), grad_t (9), row-major, the
    sum of the luminance over r^2 (1) and of the squared luminance
    differences between neighbouring cells of a column (1), and the sum of
    1/r over the rings with sin^2 theta <= 0.8 (1), and of r^-GRAZING_P over
    the rings with sin^2 theta >= 1/2 (1).
    """
    S = M * N
    K = dr.width(points.p)
    lane = dr.arange(mi.UInt32, K * N)
    rec = lane // N
    k = lane - rec * N
    km = dr.select(k > 0, k - 1, N - 1)      # azimuth wraps around
    frame = mi.Frame3f(dr.gather(mi.Vector3f, points.n, rec))
    s_c, c_c = dr.sincos(dr.two_pi * (mi.Float(k) + 0.5) / N)      # phi_k (centre)
    s_b, c_b = dr.sincos(dr.two_pi * mi.Float(k) / N)              # phi_{k-} (boundary)
    u_k = _frame_vector(frame, c_c, s_c)
    v_km = _frame_vector(frame, -s_b, c_b)
    base = rec * S

    E = mi.Color3f(0.0)
    inv_r = mi.Float(0.0)
    lum_r2 = mi.Float(0.0)
    lum_dsq = mi.Float(0.0)
    lum_prev = mi.Float(0.0)
    inv_r_seen = mi.Float(0.0)
    inv_rp_low = mi.Float(0.0)
    low = M // 2                             # the rings sin^2 theta >= 1/2
    seen = _seen_rings(M)
    gr = dr.zeros(mi.Matrix3f, K * N)
    gt = dr.zeros(mi.Matrix3f, K * N)
    L_prev = mi.Color3f(0.0)
    r_prev = mi.Float(dr.inf)
    j = mi.UInt32(0)
    while j < M:
        idx = base + j * N + k
        L_j = dr.gather(mi.Color3f, L, idx)
        r_j = dr.gather(mi.Float, r, idx)
        L_km = dr.gather(mi.Color3f, L, base + j * N + km)
        r_km = dr.gather(mi.Float, r, base + j * N + km)
        _, _, sin_p, cos_p = cell_direction(j, k, jitter(idx, seed_u), M, N)

        jf = mi.Float(j)
        sin_lo, cos_lo = dr.sqrt(jf / M), dr.safe_sqrt(1.0 - jf / M)   # theta_{j-}
        sin_hi = dr.sqrt((jf + 1.0) / M)                               # theta_{j+}
        # Translational gradient (Ward and Heckbert 1992): change of the
        # cells' projected solid angle as the walls between neighbouring
        # cells move, with the nearer of the two wall distances
        # (occlusion-aware); no wall below the first ring (j = 0).
        w_theta = dr.select(j > 0, (dr.two_pi / N) * sin_lo * dr.square(cos_lo)
                            / dr.maximum(dr.minimum(r_j, r_prev), 1e-7), 0.0)
        w_phi = (sin_hi - sin_lo) / dr.maximum(dr.minimum(r_j, r_km), 1e-7)
        gt += _outer((L_j - L_prev) * w_theta, u_k) + _outer((L_j - L_km) * w_phi, v_km)
        # Rotational gradient: derivative of the cosine-weighted integral under
        # a rotation of the normal, with the cosine-distributed samples:
        # (pi / S) sum L tan(theta) v_phi, tan(theta) taken as its mean over
        # the cell's ring (Ward and Heckbert weigh each cell by its ring's
        # tan): the jittered sample's own tan is unbounded in the last ring,
        # where cos(theta) reaches 0, and one bright grazing ray there gave a
        # record a gradient 3,500 times its irradiance (docs/measurements.md)
        v_phi = _frame_vector(frame, -sin_p, cos_p)
        gr += _outer(L_j * ((dr.pi / S) * _ring_tan(jf, M)), v_phi)
        E += L_j
        inv_r += dr.rcp(r_j)                 # escaped rays: 1 / inf = 0
        inv_r_seen += dr.select(j < seen, dr.rcp(r_j), 0.0)
        inv_rp_low += dr.select(j >= low, dr.minimum(dr.power(dr.rcp(r_j), GRAZING_P),
                                                     GRAZING_CAP), 0.0)
        lum_j = _luminance(L_j[0], L_j[1], L_j[2])
        lum_r2 += lum_j * dr.rcp(dr.square(dr.maximum(r_j, 1e-7)))
        lum_dsq += dr.select(j > 0, dr.square(lum_j - lum_prev), 0.0)
        lum_prev = lum_j
        L_prev = L_j
        r_prev = r_j
        j += 1

    return [E[0], E[1], E[2], inv_r] + [gr[a][b] for a in range(3) for b in range(3)] \
        + [gt[a][b] for a in range(3) for b in range(3)] + [lum_r2, lum_dsq, inv_r_seen,
                                                            inv_rp_low]
