"""Irradiance records: first-bounce irradiance, radius and gradients from
stratified cosine-distributed hemisphere rays.

The radiance a sample brings is the *direct* light reflected at its hit
point (next-event estimation): the record then holds first-bounce indirect
irradiance.  The emission of *cached* emitters seen by a sample (the
environment where it escapes, see :mod:`mi_splat.lights`) is added: the
direct-light stage leaves those emitters to the records.  Other emission at
the hit is not counted: direct lighting accounts for it.

From the same samples come the rotational and translational gradients
(Ward and Heckbert 1992), so that Eq. (8) can extrapolate a record to
nearby points, and the size of the irradiance's second derivative in the
tangent plane, lambda, which sets ``R_k`` (:func:`_hessian_length`): with
gradients the extrapolation's error is second order, |x^T H x| / 2, so
where the light curves records are small and where it is flat they are
large, whatever the distance to the geometry (Ward's harmonic mean distance,
the paper's rule, sees geometry only; radiance records keep it; the two
measured in docs/decisions/radius-rules.md).  Per chunk of records,
one wavefront of ``K * M * N`` lanes traces the rays
(:func:`mi_splat.hemisphere.trace`); then one lane per record walks its
``N`` azimuth columns and, in each, up its ``M`` rings
(:func:`_record_fields`): cell (j-1, k) is the previous iteration's value
and only cell (j, k-1) needs a gather, every sum stays in registers, and the
record's fields (irradiance, radius, reaches, gradients) are computed at
the end of the same lane: one kernel per chunk, whose outputs the splat's
box computation joins (:func:`mi_splat.splat.splat`).
"""

from __future__ import annotations

from dataclasses import dataclass

import drjit as dr
import mitsuba as mi

from . import jit
from .hemisphere import (RecordPoints, RecordSettings, cell_direction, chunked, gradient_scale,
                         grazing_term, jitter, record_radius, soft_nearest, trace)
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
                    routing: LightRouting | None = None, counters=None,
                    tag: str = 'irradiance'):
    """Compute one irradiance record per entry of ``points``.

    Returns ``(RecordSet, rays)`` where ``rays`` counts the rays cast
    (hemisphere rays plus shadow rays of the hits, plus path rays of extra
    bounces as a lower bound).  ``seed`` must differ between calls that
    should be independent; ``accuracy`` bounds the radii (the splat radius
    ``accuracy R_k`` lies within the settings' pixel bounds).  ``routing``
    says which emitters the records gather (default: ``LightRouting(scene)``,
    the plugin's ``'auto'``).

    With ``counters`` (:class:`mi_splat.jit.Counters`) the records are left
    unevaluated (the kernel that evaluates them, usually the splat's, also
    computes them), the hits and the radii the pixel bounds clamped are
    added to ``counters`` (``<tag>_hits``, ``<tag>_clamped_min``,
    ``<tag>_clamped_max``) and ``rays`` counts only the hemisphere rays;
    without, the records are evaluated and the hits read at once.
    """
    routing = routing or LightRouting(scene)
    return chunked(points, settings, RecordSet, lambda sub, s, counters: _compute_chunk(
        scene, routing, sub, settings, accuracy, s, path_integrator, counters, tag),
        seed, counters, tag)


def _compute_chunk(scene, routing, points, settings, accuracy, seed, path_integrator,
                   counters, tag):
    """The records of one chunk of ``points`` (unevaluated) and the shadow
    rays per hit."""
    M, N = settings.strat.M, settings.strat.N
    seed_u = jit.one(mi.UInt32, seed & 0xFFFFFFFF)
    L, r, per_hit = trace(scene, routing, points, settings, seed,
                          lambda lane, cell: jitter(lane, seed_u), path_integrator)
    v = jit.values(mi.Float, pi_over_count=dr.pi / (M * N), sector=settings.sector_bound)
    # column k spans azimuths [2 pi k, 2 pi (k + 1)) / N: with N >= SECTORS it
    # lies in sector k SECTORS / N; with fewer columns each sector takes the
    # column its centre lies in
    K, pad = len(points), points.pad
    points = points.own()
    near = dr.empty(mi.Float, K * SECTORS) if settings.sector_bound > 0 else None
    # (the records counted: not those computed only to keep arrays two wide;
    # the mask is there in every pass, so that they all have the same kernel)
    live = dr.arange(mi.UInt32, K) < jit.one(mi.UInt32, K - pad)
    sums = _record_sums(points, L, r, M, N, seed_u, near, v.sector, N >= SECTORS)

    # --------------------------- Record fields ---------------------------
    E = mi.Color3f(sums.E) * v.pi_over_count
    R = record_radius(_hessian_length(sums.hessian, mi.luminance(E), v.pi_over_count, settings),
                      sums.grazing, points, settings, accuracy, counters, live, tag)
    counters.add(f'{tag}_hits', sums.hits, live)
    grad_r = sums.grad_r
    grad_t = sums.grad_t
    # Limit the translational gradient: |grad_t,c| R <= GRADIENT_LIMIT E_c,
    # so that Eq. (8) changes a record by at most a fraction
    # GRADIENT_LIMIT a of its value within its reach a R_k (Eq. 3)
    rows = []
    for c in range(3):
        g = mi.Vector3f(grad_t[c][0], grad_t[c][1], grad_t[c][2])
        scale = gradient_scale(dr.norm(g), R, E[c])
        rows += [g.x * scale, g.y * scale, g.z * scale]
    grad_t = mi.Matrix3f(*rows)

    records = RecordSet(p=mi.Point3f(points.p), n=mi.Vector3f(points.n), E=E, R=R,
                        grad_r=grad_r, grad_t=grad_t, near=near)
    records.pad = pad
    return records, per_hit


def _hessian_length(h, Y, pi_over_count, settings):
    """``hessian_scale`` x sqrt(2 Y / lambda): the distance at which the
    first-order extrapolation's error |x^T H x| / 2 reaches the record's
    irradiance (luminance ``Y``), lambda the estimate of H's largest
    eigenvalue in size from the walk's sums ``h`` = (xx, xy, yy, walls):
    the patches' 2 x 2 Hessian (times pi / S, as E) in size, plus the walls'
    bound.  Against the exact Hessian of a floor under a black disk in a
    uniform sky it is within a factor of 3 over occluders whose curvature
    differs by 140x, and larger (smaller records) for occluders small against
    their distance (tests/test_hemisphere.py); the patches alone, whose
    terms cancel at a disk's rim, were 50x too small there.  A record that
    sees uniform light everywhere has lambda = 0: its R_k is the clamps'."""
    xx, xy, yy = (c * pi_over_count for c in h[:3])
    lam = 0.5 * dr.abs(xx + yy) + dr.sqrt(0.25 * dr.square(xx - yy) + dr.square(xy)) + h[3]
    return jit.one(mi.Float, settings.hessian_scale) * dr.sqrt(
        2.0 * dr.maximum(Y, 0.0) / dr.maximum(lam, 1e-20))


def _ring_tan(j, M):
    """The mean of tan(theta) over ring j of M cosine-distributed rings
    (sin^2 theta uniform in [j / M, (j + 1) / M]): M (F((j + 1) / M) - F(j / M)),
    F(s) = asin(sqrt(s)) - sqrt(s (1 - s)), finite in the last ring too."""
    def F(s):
        s = dr.clip(s, 0.0, 1.0)
        return dr.asin(dr.sqrt(s)) - dr.safe_sqrt(s * (1.0 - s))
    return M * (F((j + 1.0) / M) - F(j / M))


@dataclass
class RecordSums:
    """What one record's walk over its M x N cells sums (one lane each)."""
    E: mi.Color3f           # the cells' radiance (times pi / (M N): the irradiance)
    grad_r: mi.Matrix3f     # rotational gradient terms, a row per channel
    grad_t: mi.Matrix3f     # translational gradient terms (Ward and Heckbert 1992)
    hessian: tuple          # the Hessian's terms (luminance): patches' xx, xy, yy; walls' bound
    grazing: mi.Float       # sum of grazing_term(r) over the rings below 45 degrees
    hits: mi.UInt32         # rays that hit a surface


@dr.syntax
def _record_sums(points, L, r, M_host, N_host, seed_u, near, sector_bound, by_columns):
    """Per record (one lane each): the sums over its M x N cells of the
    irradiance, rotational and translational gradient terms and Hessian
    terms (:class:`RecordSums`; the grazing sum over the rings with
    sin^2 theta >= 1/2).

    The lane walks its columns k = 0..N-1 and, in each, the rings j =
    0..M-1, so cell (j-1, k) is the previous iteration's value and only cell
    (j, k-1) needs a gather.  Each column is summed on its own and then
    added to the record's sums (the order of the per-column sums of a
    reduction over columns).  With ``near`` (``sector_bound``), each
    azimuth sector's reach, ``sector_bound`` times the soft minimum of its
    grazing hits, is written there (``SECTORS`` per record): the sum of the
    columns in the sector (``by_columns``, N >= SECTORS), or the column its
    centre lies in."""
    K = dr.width(points.n)
    rec = dr.arange(mi.UInt32, K)
    nv = jit.values(mi.UInt32, M=M_host, N=N_host, low=M_host // 2)
    M, N = dr.maximum(nv.M, 1), dr.maximum(nv.N, 1)
    by_n = jit.Hidden(jit.Divisor(N_host))      # (not loop state)
    Mf, Nf = mi.Float(M), mi.Float(N)
    S = M * N
    frame = mi.Frame3f(points.n)
    base = rec * S
    two_pi_n = dr.two_pi / Nf
    pi_s = dr.pi / mi.Float(S)

    E = mi.Color3f(0.0)
    gr = dr.zeros(mi.Matrix3f, K)
    gt = dr.zeros(mi.Matrix3f, K)
    inv_rp_low = mi.Float(0.0)
    hxx, hxy, hyy = mi.Float(0.0), mi.Float(0.0), mi.Float(0.0)
    occ = mi.Float(0.0)
    hits = mi.UInt32(0)
    sector_sum = mi.Float(0.0)       # (by_columns: the current sector's grazing sum)
    sector = mi.UInt32(0)            # (otherwise: the next sector to write)
    k = mi.UInt32(0)
    while k < N:
        km = dr.select(k > 0, k - 1, N - 1)      # azimuth wraps around
        kf = mi.Float(k)
        s_c, c_c = dr.sincos(two_pi_n * (kf + 0.5))      # phi_k (centre)
        s_b, c_b = dr.sincos(two_pi_n * kf)              # phi_{k-} (boundary)
        u_k = _frame_vector(frame, c_c, s_c)
        v_km = _frame_vector(frame, -s_b, c_b)

        cE = mi.Color3f(0.0)
        cgr = dr.zeros(mi.Matrix3f, K)
        cgt = dr.zeros(mi.Matrix3f, K)
        c_inv_rp_low = mi.Float(0.0)
        chxx, chxy, chyy = mi.Float(0.0), mi.Float(0.0), mi.Float(0.0)
        cocc = mi.Float(0.0)
        L_prev = mi.Color3f(0.0)
        r_prev = mi.Float(dr.inf)
        j = mi.UInt32(0)
        while j < M:
            idx = base + j * N + k
            L_j = dr.gather(mi.Color3f, L, idx)
            r_j = dr.gather(mi.Float, r, idx)
            L_km = dr.gather(mi.Color3f, L, base + j * N + km)
            r_km = dr.gather(mi.Float, r, base + j * N + km)
            sin_t, _, sin_p, cos_p = cell_direction(j, k, jitter(idx, seed_u), Mf, Nf)

            jf = mi.Float(j)
            sin_lo, cos_lo = dr.sqrt(jf / Mf), dr.safe_sqrt(1.0 - jf / Mf)   # theta_{j-}
            sin_hi = dr.sqrt((jf + 1.0) / Mf)                                # theta_{j+}
            # Translational gradient (Ward and Heckbert 1992): change of the
            # cells' projected solid angle as the walls between neighbouring
            # cells move, with the nearer of the two wall distances
            # (occlusion-aware); no wall below the first ring (j = 0).
            r_theta = dr.maximum(dr.minimum(r_j, r_prev), 1e-7)
            r_phi = dr.maximum(dr.minimum(r_j, r_km), 1e-7)
            w_theta = dr.select(j > 0, two_pi_n * sin_lo * dr.square(cos_lo) / r_theta, 0.0)
            w_phi = (sin_hi - sin_lo) / r_phi
            cgt += _outer((L_j - L_prev) * w_theta, u_k) + _outer((L_j - L_km) * w_phi, v_km)
            # Rotational gradient: derivative of the cosine-weighted integral under
            # a rotation of the normal, with the cosine-distributed samples:
            # (pi / S) sum L tan(theta) v_phi, tan(theta) taken as its mean over
            # the cell's ring (Ward and Heckbert weigh each cell by its ring's
            # tan): the jittered sample's own tan is unbounded in the last ring,
            # where cos(theta) reaches 0, and one bright grazing ray there gave a
            # record a gradient 3,500 times its irradiance (docs/measurements.md)
            v_phi = _frame_vector(frame, -sin_p, cos_p)
            cgr += _outer(L_j * (pi_s * _ring_tan(jf, Mf)), v_phi)
            # Translational Hessian of the irradiance (its size sets R_k,
            # _hessian_length), two parts.  Patches: the cell as a patch
            # facing the record, L cos(theta) cos(theta') dA / |y - x|^2,
            # whose second derivative in the tangent plane at x = 0 is its
            # irradiance times (16 w_t w_t^T - 4 I) / r^2 (w_t the ray's
            # tangent part; summed over a sphere of uniform radiance the terms
            # cancel, as the Hessian of E does there), at the nearest of the
            # cell's and its neighbours' distances.  Walls: the motion of the
            # walls of the gradient above, to second order: each wall's term
            # once more over its distance, in size (a bound: around an
            # occluder's rim these add up where the patches' cancel).
            Y_j = mi.luminance(L_j)
            cocc += (dr.abs(Y_j - mi.luminance(L_prev)) * w_theta / r_theta
                     + dr.abs(Y_j - mi.luminance(L_km)) * w_phi / r_phi)
            r_h = dr.minimum(r_j, dr.minimum(r_prev, r_km))
            y_h = Y_j * dr.rcp(dr.square(dr.maximum(r_h, 1e-7)))
            wx, wy = sin_t * cos_p, sin_t * sin_p
            chxx += y_h * (16.0 * wx * wx - 4.0)
            chxy += y_h * (16.0 * wx * wy)
            chyy += y_h * (16.0 * wy * wy - 4.0)
            cE += L_j
            c_inv_rp_low += dr.select(j >= nv.low, grazing_term(r_j), 0.0)
            hits += dr.select(dr.isfinite(r_j), 1, 0)
            L_prev = L_j
            r_prev = r_j
            j += 1

        E += cE
        gr += cgr
        gt += cgt
        inv_rp_low += c_inv_rp_low
        hxx += chxx
        hxy += chxy
        hyy += chyy
        occ += cocc
        if near is not None:
            if by_columns:
                # columns of sector k SECTORS / N: written after its last
                sector_sum += c_inv_rp_low
                s_k = by_n.value.div(k * SECTORS)
                last = (k + 1 == N) | (by_n.value.div((k + 1) * SECTORS) != s_k)
                dr.scatter(near, sector_bound * soft_nearest(sector_sum),
                           rec * SECTORS + s_k, last)
                sector_sum = dr.select(last, 0.0, sector_sum)
            else:
                # sectors i whose centre lies in column k: (2 i + 1) N // (2 SECTORS) == k
                while (sector < SECTORS) & (((2 * sector + 1) * N) // (2 * SECTORS) == k):
                    dr.scatter(near, sector_bound * soft_nearest(c_inv_rp_low),
                               rec * SECTORS + sector)
                    sector += 1
        k += 1

    return RecordSums(E=E, grad_r=gr, grad_t=gt, hessian=(hxx, hxy, hyy, occ),
                      grazing=inv_rp_low, hits=hits)
