"""Splatting of radiance records (paper, Section 4.2, Eq. 9).

A radiance record k contributes at a G-buffer sample p of a glossy surface
where its weight passes Eq. (3) (the same weight, Eq. 2, with the radiance
accuracy).  Its contribution is the outgoing glossy radiance::

    L_o(p, w_o) = sum_{l < n} sum_m c_l^m(w_o) lambda'_l^m(p)          (9)

``lambda'`` is the record's incoming radiance, extrapolated to p with its
translational gradients and rotated from the record's frame to the frame
at p; ``c(w_o)`` is the cosine-weighted glossy BRDF at p projected onto HSH
(:mod:`mi_splat.brdf`, tabulated over ``cos(theta_o)``; the azimuth of w_o
is a z-rotation).  The rotation is split as in :func:`mi_splat.hsh.rotate`:

* *flat pairs* (the normals agree to ``FLAT_EPS``; every pair on a planar
  glossy surface): no tilt, and the two z-rotations fold into expressing
  ``w_o`` in the record's frame, so Eq. (9) is one loop over the n (n + 1) / 2
  cosine-type BRDF coefficients;
* *tilted pairs*: z-rotation of the record to the tilt axis, the Galerkin
  tilt matrix (:class:`mi_splat.hsh.TiltTable`, interpolated in beta, block
  diagonal), and ``w_o`` in the tilted frame.

The (record, sample) pairs are those of the irradiance splat (each record's
box of tiles, a tile culled where the record's sphere misses its visible
points: :func:`mi_splat.splat.pair_tile`), tested, compressed, and
evaluated one lane per pair; ``w L_o`` (never negative) and ``w`` are scatter-added into a
:class:`mi_splat.splat.SplatBuffer`.
"""

from __future__ import annotations

import drjit as dr
import mitsuba as mi

from . import brdf, hsh, jit
from .records import RadianceRecordSet
from .splat import (TILE, SplatBuffer, SplatTarget, SplatWork, Weighting, contributes, pair_tile,
                    prepare, record_weight, sphere_meets_tile)

FLAT_EPS = 1e-6            # 1 - n . n_k below which a pair is not tilted
MAX_CANDIDATES = 1 << 24   # (record, sample) candidates per launch
TILT_CHUNK = 1 << 17       # tilted pairs per launch (scratch: pairs x n^2 colours)


def splat_radiance(records: RadianceRecordSet | None, target: SplatTarget, buffer: SplatBuffer,
                   weighting: Weighting, materials) -> dict:
    """Accumulate ``records`` into ``buffer`` (in place).  Returns the work
    done: candidate (record, sample) pairs, and the flat and tilted pairs
    that passed Eq. (3)."""
    work = SplatWork()
    if records is None or len(records) == 0 or not materials.cached:
        return work
    K = len(records)
    gb, grid = target.gb, target.grid
    # the irradiance splat's boxes of tiles (records made only to keep
    # arrays two wide get none), and its pairs: each (record, tile) pair's
    # TILE x TILE pixels, every sample of each
    boxes = prepare(records, target, weighting)
    last = jit.one(mi.UInt32, K - 1)
    pairs = jit.read_int(dr.gather(mi.UInt32, boxes.offsets, last)
                         + dr.gather(mi.UInt32, boxes.count, last))
    per_pair = TILE * TILE * grid.spp
    total = pairs * per_pair
    work.candidates = total
    for start in range(0, total, MAX_CANDIDATES):
        n = min(MAX_CANDIDATES, total - start)
        rec, sample, w, tilted = _pairs(boxes, target, weighting.dev.accuracy, per_pair,
                                        start, n)
        dr.eval(rec, sample, w, tilted)
        flat = jit.compress(~tilted)
        tilt = jit.compress(tilted)
        work.flat += dr.width(flat)
        work.tilted += dr.width(tilt)
        if dr.width(flat) > 0:
            r, s, ww = [dr.gather(type(v), v, flat) for v in (rec, sample, w)]
            buffer.add(s, weighting.accumulated(ww), _eval_flat(records, gb, materials, r, s))
            buffer.eval()
        for t0 in range(0, dr.width(tilt), TILT_CHUNK):
            part = dr.gather(mi.UInt32, tilt, dr.arange(mi.UInt32, min(TILT_CHUNK,
                             dr.width(tilt) - t0)) + jit.one(mi.UInt32, t0))
            r, s, ww = [dr.gather(type(v), v, part) for v in (rec, sample, w)]
            buffer.add(s, weighting.accumulated(ww), _eval_tilted(records, gb, materials, r, s))
            buffer.eval()
    buffer.eval()
    return work


def _pairs(boxes, target, accuracy, per_pair: int, start, n):
    """Candidate pairs ``start .. start + n`` of ``boxes``' (record, tile)
    pairs (:func:`mi_splat.splat.pair_tile`), ``per_pair`` samples each: the
    record, the sample, and the tests (the tile culled where the record's
    sphere misses its visible points, the pixel in the record's box, a
    glossy sample, Eq. 3); returns the passing pairs' record, sample,
    weight and whether they are tilted."""
    records, gb, grid = boxes.records, target.gb, target.grid
    K = len(records)
    q = dr.arange(mi.UInt32, n) + jit.one(mi.UInt32, start)
    pair, within = jit.Divisor(per_pair).divmod(q)
    rec, tile_x, tile_y = pair_tile(boxes.offsets, boxes.ntx, boxes.tx0, boxes.ty0, K, pair)
    pixel, s_in = grid.dev.by_spp.divmod(within)
    px = tile_x * TILE + mi.Int32(pixel & (TILE - 1))
    py = tile_y * TILE + mi.Int32(pixel // TILE)
    x0, y0, x1, y1 = [dr.gather(mi.Int32, b, rec) for b in
                      (boxes.x0, boxes.y0, boxes.x1, boxes.y1)]
    pk = dr.gather(mi.Point3f, records.p, rec)
    Rk = dr.gather(mi.Float, records.R, rec)
    ntx_img = (grid.dev.width + TILE - 1) // TILE
    active = sphere_meets_tile(pk, accuracy * Rk, tile_x, tile_y, target.tiles, ntx_img, True)
    active &= (px >= x0) & (px <= x1) & (py >= y0) & (py <= y1)
    sample = mi.UInt32(py * mi.Int32(grid.dev.width) + px) * grid.dev.spp + s_in
    active &= dr.gather(mi.UInt32, gb.mat, sample, active) != brdf.NONE
    p = dr.gather(mi.Point3f, gb.p, sample, active)
    nrm = dr.gather(mi.Vector3f, gb.n, sample, active)
    nk = dr.gather(mi.Vector3f, records.n, rec, active)
    w = record_weight(p, nrm, pk, nk, Rk)                          # Eq. (2)
    active &= contributes(w, p, nrm, pk, nk, Rk, accuracy)         # Eq. (3)
    tilted = dr.dot(nrm, nk) < 1.0 - FLAT_EPS
    keep = jit.compress(active)
    return (dr.gather(mi.UInt32, rec, keep), dr.gather(mi.UInt32, sample, keep),
            dr.gather(mi.Float, w, keep), dr.gather(mi.Bool, tilted, keep))


def _lookup_bin(cos_o):
    """Bin and interpolation weight of ``cos(theta_o)`` in a BRDF table."""
    t = dr.clip(cos_o * (brdf.BINS - 1), 0.0, brdf.BINS - 1.0)
    b0 = dr.minimum(mi.UInt32(t), brdf.BINS - 2)
    return b0, t - mi.Float(b0)


def _brdf_coeff(materials, mat, b0, f, q, active):
    """Cosine-type BRDF coefficient q of material ``mat`` (RGB), interpolated."""
    nq = materials.order * (materials.order + 1) // 2
    base = (mat * brdf.BINS + b0) * nq + q
    c0 = dr.gather(mi.Color3f, materials.tables, base, active)
    c1 = dr.gather(mi.Color3f, materials.tables, base + nq, active)
    return c0 + (c1 - c0) * f


def _extrapolated(records, k, i, ds, dt, active):
    """Coefficient i of record k, moved by (ds, dt) along its tangent axes."""
    idx = k * hsh.count(records.order) + i
    lam = dr.gather(mi.Color3f, records.L, idx, active)
    gs = dr.gather(mi.Color3f, records.grad_s, idx, active)
    gt = dr.gather(mi.Color3f, records.grad_t, idx, active)
    return lam + gs * ds + gt * dt


def _pair_setup(records, gb, materials, k, s):
    frame = mi.Frame3f(dr.gather(mi.Vector3f, records.n, k))
    pk = dr.gather(mi.Point3f, records.p, k)
    p = dr.gather(mi.Point3f, gb.p, s)
    wo = -dr.gather(mi.Vector3f, gb.d, s)
    dp = frame.to_local(p - pk)
    mat = dr.gather(mi.UInt32, gb.mat, s)
    order = dr.gather(mi.UInt32, materials.orders, mat)
    return frame, dp, wo, mat, order


@dr.syntax
def _eval_flat(records, gb, materials, k, s):
    """Eq. (9) for pairs whose normals agree: w_o in the record's frame, one
    term per cosine-type BRDF coefficient, each meeting the record's (l, m)
    and (l, -m) coefficients rotated by the azimuth of w_o."""
    frame, dp, wo, mat, order = _pair_setup(records, gb, materials, k, s)
    wl = frame.to_local(wo)
    ok = wl.z > 0
    b0, f = _lookup_bin(wl.z)
    phi = dr.atan2(wl.y, wl.x)
    nq = order * (order + 1) // 2
    Lo = mi.Color3f(0.0)
    q, l, m = mi.UInt32(0), mi.UInt32(0), mi.UInt32(0)
    while ok & (q < nq):
        c = _brdf_coeff(materials, mat, b0, f, q, ok)
        centre = l * l + l
        lam_p = _extrapolated(records, k, centre + m, dp.x, dp.y, ok)
        lam_m = _extrapolated(records, k, centre - m, dp.x, dp.y, ok & (m > 0))
        sn, cs = dr.sincos(mi.Float(m) * phi)
        Lo += c * dr.select(m > 0, cs * lam_p + sn * lam_m, lam_p)
        q += 1
        m += 1
        new_band = m > l
        l = dr.select(new_band, l + 1, l)
        m = dr.select(new_band, 0, m)
    return dr.maximum(Lo, 0.0)


@dr.syntax
def _eval_tilted(records, gb, materials, k, s):
    """Eq. (9) for tilted pairs: the record's coefficients, extrapolated and
    turned about its normal to the tilt axis (scratch buffer), then the
    tilt matrix row by row, each row dotted with the BRDF coefficient of
    the pixel's frame."""
    order_r = records.order
    n2 = hsh.count(order_r)
    table, T, blk_lo, blk_w, perm = materials.tilt_table(order_r)
    P = dr.width(k)
    frame, dp, wo, mat, order = _pair_setup(records, gb, materials, k, s)
    n = dr.gather(mi.Vector3f, gb.n, s)
    nl = frame.to_local(n)
    beta = dr.atan2(dr.sqrt(dr.square(nl.x) + dr.square(nl.y)), nl.z)
    psi = dr.atan2(nl.y, nl.x)
    # w_o in the tilted frame: turn by -psi about z, then by -beta about y
    wl = frame.to_local(wo)
    sp, cp = dr.sincos(psi)
    wx = cp * wl.x + sp * wl.y
    wy = -sp * wl.x + cp * wl.y
    sb, cb = dr.sincos(beta)
    w2 = mi.Vector3f(cb * wx - sb * wl.z, wy, sb * wx + cb * wl.z)
    ok = w2.z > 0
    b0, f = _lookup_bin(w2.z)
    phi_o = dr.atan2(w2.y, w2.x)
    tb = dr.clip(beta / table.beta_max, 0.0, 1.0) * (table.steps - 1)
    t0 = dr.minimum(mi.UInt32(tb), table.steps - 2)
    tf = tb - mi.Float(t0)

    # lambda' = rotate_z(lambda(p), psi), stored per pair
    scratch = dr.zeros(mi.Float, P * n2 * 3)
    lane = dr.arange(mi.UInt32, P)
    i, l = mi.UInt32(0), mi.Int32(0)
    while ok & (i < n2):
        m = mi.Int32(i) - l * l - l
        am = mi.UInt32(dr.abs(m))
        centre = mi.UInt32(l * l + l)
        a = _extrapolated(records, k, centre + am, dp.x, dp.y, ok)
        b = _extrapolated(records, k, centre - am, dp.x, dp.y, ok & (am > 0))
        sn, cs = dr.sincos(mi.Float(am) * psi)
        v = dr.select(m > 0, a * cs + b * sn, dr.select(m < 0, b * cs - a * sn, a))
        dr.scatter(scratch, v, lane * n2 + i, ok)
        i += 1
        l = dr.select(mi.Int32(i) >= (l + 1) * (l + 1), l + 1, l)
    dr.eval(scratch)

    # Lo = sum_r c''_{perm r} sum_c T[r, c] lambda'_{perm c}
    Lo = mi.Color3f(0.0)
    r = mi.UInt32(0)
    while ok & (r < n2):
        i_r = dr.gather(mi.UInt32, perm, r)
        l_r = mi.UInt32(dr.floor(dr.sqrt(mi.Float(i_r))))
        m_r = mi.Int32(i_r) - mi.Int32(l_r * l_r + l_r)
        am = mi.UInt32(dr.abs(m_r))
        live = ok & (l_r < order)
        c = _brdf_coeff(materials, mat, b0, f, l_r * (l_r + 1) // 2 + am, live)
        sn, cs = dr.sincos(mi.Float(am) * phi_o)
        c *= dr.select(m_r > 0, cs, dr.select(m_r < 0, sn, 1.0))
        acc = mi.Color3f(0.0)
        col = dr.gather(mi.UInt32, blk_lo, r)
        end = col + dr.gather(mi.UInt32, blk_w, r)
        while live & (col < end):
            base = (t0 * n2 + r) * n2 + col
            tv = dr.lerp(dr.gather(mi.Float, T, base, live),
                         dr.gather(mi.Float, T, base + n2 * n2, live), tf)
            j = dr.gather(mi.UInt32, perm, col)
            acc += tv * dr.gather(mi.Color3f, scratch, lane * n2 + j, live)
            col += 1
        Lo += c * acc
        r += 1
    return dr.maximum(Lo, 0.0)
