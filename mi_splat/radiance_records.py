"""Radiance records (Krivanek et al. 2005): incoming radiance projected on
hemispherical harmonics, with translational gradients, from stratified
equal-solid-angle hemisphere rays.

The rays are those of irradiance records (:func:`mi_splat.hemisphere.trace`,
the same jitter function, the same light along each ray); so are the
radius rule (:func:`mi_splat.hemisphere.record_radius`: harmonic mean,
grazing bound, screen-space clamps) and the gradient limit
(:func:`mi_splat.hemisphere.gradient_scale`).  What differs is the
projection: the cells have equal solid angle (no cosine weight), and each
record's radiance is projected on the HSH basis rather than integrated
against the cosine.  It is all Dr.Jit: no host round trip.
"""

from __future__ import annotations

import drjit as dr
import mitsuba as mi

from . import hsh, jit
from .hemisphere import (RecordPoints, RecordSettings, chunked, gradient_scale, grazing_term,
                         harmonic_mean, jitter, record_radius, trace)
from .lights import LightRouting
from .records import RadianceRecordSet


def compute_radiance_records(scene: mi.Scene, points: RecordPoints, settings: RecordSettings,
                             order: int, accuracy: float, seed: int, path_integrator=None,
                             routing: LightRouting | None = None, counters=None,
                             tag: str = 'radiance'):
    """Compute one radiance record (HSH order ``order``) per entry of
    ``points``; ``accuracy`` is the radiance accuracy (for the radius clamp).
    Returns ``(RadianceRecordSet, rays)``; with ``counters``, the radii the
    screen-space bounds clamped are counted there (``<tag>_clamped_min``,
    ``<tag>_clamped_max``) and the records' hits (``<tag>_hits``); without,
    ``rays`` counts the hits' shadow rays too."""
    routing = routing or LightRouting(scene)
    return chunked(points, settings, RadianceRecordSet, lambda sub, s, counters: _radiance_chunk(
        scene, routing, sub, settings, order, accuracy, s, path_integrator, counters, tag),
        seed, counters, tag)


def _tables(order: int, M: int, N: int, seed_u):
    """Per cell s = j N + k of the M x N equal-solid-angle cells, the
    ``order^2`` basis values each projection sum weighs the cell by
    (index ``s order^2 + i``): ``B`` at the cell's jittered sample times its
    solid angle 2 pi / (M N), for the coefficients; ``A_theta`` at the wall
    below ring j (polar angle theta_j-, azimuth at the column's centre) times
    dphi sin(theta) cos(theta), zero for j = 0; ``A_phi`` at the wall before
    column k (the ring's middle, azimuth phi_k-) times theta_j+ - theta_j-.
    One kernel, a lane per entry (it picks its own basis function); also
    the cells' jitter, the one pattern every record of the chunk uses."""
    n2 = hsh.count(order)
    nv = jit.values(mi.UInt32, M=M, N=N)
    Mf, Nf = mi.Float(dr.maximum(nv.M, 1)), mi.Float(dr.maximum(nv.N, 1))
    cell, i = jit.Divisor(n2).divmod(dr.arange(mi.UInt32, M * N * n2))
    j, k = jit.Divisor(N).divmod(cell)
    jf, kf = mi.Float(j), mi.Float(k)
    u = jitter(cell, seed_u)
    dphi = dr.two_pi / Nf

    def at(cos_t, phi, weight):
        s, c = dr.sincos(phi)
        value = mi.Float(0.0)
        for q, b in enumerate(hsh.basis(order, cos_t, c, s, sqrt=dr.safe_sqrt)):
            value = dr.select(i == q, b, value)
        return value * weight
    cos_lo, cos_hi = 1.0 - jf / Mf, 1.0 - (jf + 1.0) / Mf                # theta_j-, theta_j+
    th_lo, th_hi = dr.acos(cos_lo), dr.acos(cos_hi)
    sin_lo = dr.safe_sqrt(1.0 - cos_lo * cos_lo)
    tables = {
        'B': at(1.0 - (jf + u.x) / Mf, dphi * (kf + u.y), dr.two_pi / (Mf * Nf)),
        'A_theta': at(cos_lo, dphi * (kf + 0.5), dr.select(j > 0, dphi * sin_lo * cos_lo, 0.0)),
        'A_phi': at(dr.cos(0.5 * (th_lo + th_hi)), dphi * kf, th_hi - th_lo)}
    cells = dr.arange(mi.UInt32, M * N)
    pattern = jitter(cells, seed_u)
    dr.eval(*tables.values(), pattern)
    return tables, pattern


@dr.syntax
def _projection(L, r, tables, K, M_host, N_host, n2: int, low_cos):
    """One lane per (record, coefficient i): the walk over the record's
    M x N cells (cell (j-1, k) is the previous iteration's, (j, k-1) one
    gather) that sums, per channel, the coefficient ``lambda_i = sum L H_i
    Omega`` and its translational gradient along the record's tangent axes
    (Ward and Heckbert 1992, the cosine weight replaced by H_i: a wall
    between two cells moves as the record moves; r the nearer of the two
    hit distances), and per lane the record's 1/r sum and grazing sum (the
    rings below 45 degrees' elevation, cos(theta) < ``low_cos``)."""
    lane = dr.arange(mi.UInt32, K * n2)
    rec, i = jit.Divisor(n2).divmod(lane)
    nv = jit.values(mi.UInt32, M=M_host, N=N_host)
    M, N = dr.maximum(nv.M, 1), dr.maximum(nv.N, 1)
    S = M * N
    Mf, Nf = mi.Float(M), mi.Float(N)
    dphi = dr.two_pi / Nf
    base = rec * S
    lam = mi.Color3f(0.0)
    g_s = mi.Color3f(0.0)
    g_t = mi.Color3f(0.0)
    inv_r = mi.Float(0.0)
    grazing = mi.Float(0.0)
    k = mi.UInt32(0)
    while k < N:
        km = dr.select(k > 0, k - 1, N - 1)          # azimuth wraps around
        kf = mi.Float(k)
        s_c, c_c = dr.sincos(dphi * (kf + 0.5))      # u_k at the column's centre
        s_b, c_b = dr.sincos(dphi * kf)              # v_k- at its first wall
        L_prev = mi.Color3f(0.0)
        r_prev = mi.Float(dr.inf)
        j = mi.UInt32(0)
        while j < M:
            cell = j * N + k
            L_j = dr.gather(mi.Color3f, L, base + cell)
            r_j = dr.gather(mi.Float, r, base + cell)
            L_km = dr.gather(mi.Color3f, L, base + j * N + km)
            r_km = dr.gather(mi.Float, r, base + j * N + km)
            at = cell * n2 + i
            b = dr.gather(mi.Float, tables['B'], at)
            a_theta = dr.gather(mi.Float, tables['A_theta'], at)
            a_phi = dr.gather(mi.Float, tables['A_phi'], at)
            G_theta = (L_j - L_prev) * (a_theta / dr.maximum(dr.minimum(r_j, r_prev), 1e-7))
            G_phi = (L_j - L_km) * (a_phi / dr.maximum(dr.minimum(r_j, r_km), 1e-7))
            lam += L_j * b
            g_s += G_theta * c_c - G_phi * s_b
            g_t += G_theta * s_c + G_phi * c_b
            inv_r += dr.rcp(r_j)                       # escaped rays: 1 / inf = 0
            below = 1.0 - (mi.Float(j) + 0.5) / Mf < low_cos
            grazing += dr.select(below, grazing_term(r_j), 0.0)
            L_prev = L_j
            r_prev = r_j
            j += 1
        k += 1
    return rec, i, lam, g_s, g_t, inv_r, grazing


def _radiance_chunk(scene, routing, points, settings, order, accuracy, seed, path_integrator,
                    counters, tag):
    """Radiance records of a chunk (Krivanek et al. 2005), unevaluated, and
    the shadow rays per hit.  All records of the chunk share one jitter
    pattern (seeded per chunk), so that the basis values of their cells are
    one table (:func:`_tables`)."""
    M, N = settings.strat.M, settings.strat.N
    n2 = hsh.count(order)
    K, pad = len(points), points.pad
    seed_u = jit.one(mi.UInt32, seed & 0xFFFFFFFF)
    tables, u = _tables(order, M, N, seed_u)
    L, r, per_hit = trace(scene, routing, points, settings, seed,
                          lambda lane, cell: mi.Point2f(dr.gather(mi.Float, u.x, cell),
                                                        dr.gather(mi.Float, u.y, cell)),
                          path_integrator, uniform=True)
    points = points.own()
    live = dr.arange(mi.UInt32, K) < jit.one(mi.UInt32, K - pad)
    hits = dr.zeros(mi.UInt32, K)
    ray_rec, _ = jit.Divisor(M * N).divmod(dr.arange(mi.UInt32, K * M * N))
    dr.scatter_reduce(dr.ReduceOp.Add, hits, mi.UInt32(dr.isfinite(r)), ray_rec,
                      mode=dr.ReduceMode.Local)
    counters.add(f'{tag}_hits', hits, live)

    low_cos = jit.one(mi.Float, 0.5 ** 0.5)
    rec, i, lam, g_s, g_t, inv_r, grazing = _projection(L, r, tables, K, M, N, n2, low_cos)
    first = i == 0
    # (every lane of a record sums the same 1/r and grazing terms: the first's are kept)
    sums = dr.zeros(mi.Float, K * 2)
    dr.scatter(sums, inv_r, rec * 2, first)
    dr.scatter(sums, grazing, rec * 2 + 1, first)
    lam0, gs0, gt0 = (dr.zeros(mi.Color3f, K) for _ in range(3))
    for src, dst in ((lam, lam0), (g_s, gs0), (g_t, gt0)):
        dr.scatter(dst, src, rec, first)
    dr.eval(sums, lam0, gs0, gt0, lam, g_s, g_t)
    R = record_radius(harmonic_mean(dr.gather(mi.Float, sums, dr.arange(mi.UInt32, K) * 2), M * N),
                      dr.gather(mi.Float, sums, dr.arange(mi.UInt32, K) * 2 + 1), points,
                      settings, accuracy, counters, live, tag)
    # Gradient limit, the constant coefficient standing for the irradiance:
    # |grad lambda_0| R <= GRADIENT_LIMIT lambda_0 per channel, the same
    # factor for every coefficient of that channel
    scale = mi.Color3f(*[gradient_scale(dr.sqrt(dr.square(gs0[c]) + dr.square(gt0[c])), R,
                                        lam0[c]) for c in range(3)])
    scale_i = dr.gather(mi.Color3f, scale, rec)

    def flat(v):            # (record * n2 + i) * 3 + channel
        out = dr.zeros(mi.Float, K * n2 * 3)
        for c in range(3):
            dr.scatter(out, v[c], lane3 + c)
        return out
    lane3 = (rec * n2 + i) * 3
    records = RadianceRecordSet(order=order, p=mi.Point3f(points.p), n=mi.Vector3f(points.n),
                                R=R, L=flat(lam), grad_s=flat(g_s * scale_i),
                                grad_t=flat(g_t * scale_i)).eval()
    records.pad = pad
    return records, per_hit
