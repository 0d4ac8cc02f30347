"""Radiance records (Krivanek et al. 2005): incoming radiance projected on
hemispherical harmonics, with translational gradients, from stratified
equal-solid-angle hemisphere rays."""

from __future__ import annotations

import drjit as dr
import mitsuba as mi
import numpy as np

from . import hsh, jit
from .hemisphere import RecordPoints, RecordSettings, chunked, clamp_radius, radius_bounds, trace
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
    ``<tag>_clamped_max``)."""
    routing = routing or LightRouting(scene)
    return chunked(points, settings, RadianceRecordSet, lambda sub, c: _radiance_chunk(
        scene, routing, sub, settings, order, accuracy, seed * 7919 + c, path_integrator,
        counters, tag))


def _radiance_chunk(scene, routing, points, settings, order, accuracy, seed, path_integrator,
                   counters=None, tag='radiance'):
    """Radiance records of a chunk (Krivanek et al. 2005).

    The M x N cells have equal solid angle (uniform, not cosine-distributed
    samples: the projection has no cosine weight), so ``Omega_cell L_cell
    H_i(w)`` is an unbiased estimate of each cell's share of a coefficient.
    All records of the chunk share one jitter pattern (seeded per chunk), so
    every record's samples have the same local directions and the
    projection onto HSH and the gradient sums are dense matrix products of
    the (records x samples) radiance with constant (samples x coefficients)
    matrices, done by BLAS on the host:

    * coefficient i: ``lambda_i = sum_cells L_cell H_i(w_cell) Omega_cell``;
    * translational gradient (Ward and Heckbert 1992, with the cosine weight
      of irradiance replaced by ``H_i``): a wall between cells moves as the
      record moves; a wall at polar angle theta_j- between rings j-1 and j
      of column k adds ``(L_jk - L_j-1,k) dphi sin(theta) cos(theta) / r
      H_i(theta_j-, phi_k) u_k`` and a wall at azimuth phi_k- between
      columns adds ``(L_jk - L_j,k-1) (theta_j+ - theta_j-) / r
      H_i(theta_j, phi_k-) v_k``, r the nearer of the two hit distances.

    The gradient is limited like the irradiance one, with the constant
    coefficient standing for the irradiance: ``|grad lambda_0| R <= lambda_0``
    (per channel, the same factor for every coefficient).
    """
    M, N = settings.strat.M, settings.strat.N
    S = M * N
    K = len(points)
    rng = np.random.default_rng(seed & 0x7FFFFFFF)
    u = rng.random((S, 2)).astype(np.float32)           # one jitter pattern per chunk
    ux, uy = mi.Float(u[:, 0]), mi.Float(u[:, 1])
    L, r, per_hit = trace(scene, routing, points, settings, seed,
                          lambda lane, cell: mi.Point2f(dr.gather(mi.Float, ux, cell),
                                                        dr.gather(mi.Float, uy, cell)),
                          path_integrator, uniform=True)
    Ln = jit.read(L).T.reshape(K, M, N, 3).astype(np.float64)
    rn = jit.read(r).reshape(K, M, N).astype(np.float64)
    rays = K * S + int(np.count_nonzero(np.isfinite(rn))) * per_hit
    points = points.own()

    # Sample directions and cell geometry (float64)
    u64 = u.astype(np.float64).reshape(M, N, 2)
    j = np.arange(M)[:, None]
    k = np.arange(N)[None, :]
    theta = np.arccos(1.0 - (j + u64[..., 0]) / M)         # equal solid-angle rings
    phi = 2 * np.pi * (k + u64[..., 1]) / N
    dphi = 2 * np.pi / N
    th_lo = np.arccos(1.0 - np.arange(M) / M)             # theta_j-
    th_hi = np.arccos(1.0 - np.arange(1, M + 1) / M)      # theta_j+
    omega = dphi * (np.cos(th_lo) - np.cos(th_hi))        # cell solid angle, per ring

    def basis_at(th, ph):
        d = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], -1)
        return hsh.basis_np(order, d)                       # (M, N, n2)

    n2 = hsh.count(order)
    B = basis_at(theta, phi) * omega[:, None, None]
    Lm = Ln.transpose(0, 3, 1, 2).reshape(K * 3, S)         # rows (record, channel)
    lam = (Lm @ B.reshape(S, n2)).reshape(K, 3, n2)

    # Translational gradient, record-local tangent axes (s, t)
    phi_c = 2 * np.pi * (np.arange(N) + 0.5) / N
    phi_b = 2 * np.pi * np.arange(N) / N
    A_theta = basis_at(np.broadcast_to(th_lo[:, None], (M, N)), np.broadcast_to(phi_c, (M, N))) \
        * (dphi * np.sin(th_lo) * np.cos(th_lo))[:, None, None]
    A_theta[0] = 0.0                                          # no wall below ring 0
    th_mid = 0.5 * (th_lo + th_hi)
    A_phi = basis_at(np.broadcast_to(th_mid[:, None], (M, N)), np.broadcast_to(phi_b, (M, N))) \
        * (th_hi - th_lo)[:, None, None]
    with np.errstate(invalid='ignore'):
        dL_theta = Ln - np.roll(Ln, 1, axis=1)
        r_theta = np.minimum(rn, np.roll(rn, 1, axis=1))
        dL_phi = Ln - np.roll(Ln, 1, axis=2)
        r_phi = np.minimum(rn, np.roll(rn, 1, axis=2))
    G_theta = dL_theta / np.maximum(r_theta, 1e-7)[..., None]
    G_phi = dL_phi / np.maximum(r_phi, 1e-7)[..., None]
    u_s, u_t = np.cos(phi_c), np.sin(phi_c)                  # u_k
    v_s, v_t = -np.sin(phi_b), np.cos(phi_b)                 # v_k-

    def wall_sum(G, A, axis_weight):
        Gm = (G * axis_weight[None, None, :, None]).transpose(0, 3, 1, 2).reshape(K * 3, S)
        return (Gm @ A.reshape(S, n2)).reshape(K, 3, n2)
    grad_s = wall_sum(G_theta, A_theta, u_s) + wall_sum(G_phi, A_phi, v_s)
    grad_t = wall_sum(G_theta, A_theta, u_t) + wall_sum(G_phi, A_phi, v_t)

    # Harmonic-mean distance, clamped in screen space
    inv_r = np.sum(1.0 / rn.reshape(K, S), axis=1)
    R = np.where(inv_r > 0, S / np.where(inv_r > 0, inv_r, 1.0), np.inf)
    R_k = jit.host(mi.Float, R.astype(np.float32))
    if counters is not None and points.R is None:
        lo, hi = radius_bounds(points, settings, accuracy)
        counters.add(f'{tag}_clamped_min', 1, R_k <= lo * 1.0001)
        counters.add(f'{tag}_clamped_max', 1, R_k >= hi * 0.9999)
    R = jit.read(clamp_radius(R_k, points, settings, accuracy)).astype(np.float64)

    # Gradient limit: |grad lambda_0| R <= lambda_0 per channel
    g0 = np.hypot(grad_s[..., 0], grad_t[..., 0]) * R[:, None]
    lam0 = np.maximum(lam[..., 0], 0.0)
    scale = np.where(g0 > lam0, lam0 / np.maximum(g0, 1e-30), 1.0)[..., None]
    grad_s, grad_t = grad_s * scale, grad_t * scale

    flat = lambda a: jit.host(mi.Float, np.ascontiguousarray(a.transpose(0, 2, 1), np.float32))  # noqa: E731
    records = RadianceRecordSet(order=order, p=mi.Point3f(points.p), n=mi.Vector3f(points.n),
                                R=jit.host(mi.Float, R.astype(np.float32)), L=flat(lam),
                                grad_s=flat(grad_s), grad_t=flat(grad_t)).eval()
    return records, rays
