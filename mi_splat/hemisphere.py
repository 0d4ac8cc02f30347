"""Record computation: stratified hemisphere sampling at a batch of points.

For each new record the hemisphere above ``p_k`` is split into ``M`` x ``N``
cells of equal projected solid angle (Ward and Heckbert 1992): cell (j, k)
spans ``sin^2(theta) in [j/M, (j+1)/M]`` and ``phi in [2 pi k/N, 2 pi (k+1)/N]``,
and one jittered, cosine-distributed ray is cast in each.  The radiance a
sample brings is the *direct* light reflected at its hit point (next-event
estimation): the record then holds first-bounce indirect irradiance.  The
emission of *cached* emitters seen by a sample (the environment where it
escapes, see :mod:`mi_splat.lights`) is added: the direct-light stage leaves
those emitters to the records.  Other emission at the hit is not counted:
direct lighting accounts for it.

From the same samples come the harmonic-mean distance ``R_k`` and the
rotational and translational gradients (Ward and Heckbert 1992), so that
Eq. (8) can extrapolate a record to nearby points.

Per chunk of records, one wavefront of ``K * M * N`` lanes traces the rays;
then one lane per (record, azimuth column) walks up its column and sums the
irradiance and gradient terms in registers (:func:`_reduce_columns`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import drjit as dr
import mitsuba as mi

import numpy as np

from . import hsh
from .direct import hit_direct, hit_rays
from .lights import LightRouting
from .records import RadianceRecordSet, RecordSet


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


@dataclass(frozen=True)
class RecordSettings:
    strat: Stratification
    accuracy: float
    min_radius: float      # bounds on the splat radius a R_k, in pixels
    max_radius: float
    extra_bounces: int = 0  # bounces beyond the first (max_depth - 3)
    max_lanes: int = 1 << 22  # lanes of one hemisphere wavefront


def _frame_vector(frame: mi.Frame3f, x, y, z=0.0) -> mi.Vector3f:
    return frame.to_world(mi.Vector3f(x, y, z))


def _outer(color: mi.Color3f, v: mi.Vector3f) -> mi.Matrix3f:
    """The matrix whose row c is ``color[c] * v`` (a gradient per channel)."""
    return mi.Matrix3f(color[0] * v.x, color[0] * v.y, color[0] * v.z,
                       color[1] * v.x, color[1] * v.y, color[1] * v.z,
                       color[2] * v.x, color[2] * v.y, color[2] * v.z)


def incident_radiance(scene, routing, sampler, ray, extra_bounces, path_integrator,
                      active=True):
    """Radiance arriving along ``ray`` *excluding* the emission at its hit
    that direct light counts (see :func:`_incident_radiance`); zero where
    ``active`` is false."""
    ray = mi.Ray3f(ray)
    L, _, _ = _incident_radiance(scene, routing, sampler, ray, extra_bounces, path_integrator,
                                 active)
    return L


def _incident_radiance(scene, routing, sampler, ray, extra_bounces, path_integrator,
                       active=True):
    """Radiance arriving along hemisphere rays: the emission of the cached
    emitters seen along them (``routing``, :mod:`mi_splat.lights`), and the
    direct light reflected at the hit (NEE: exact delta lights, one sample of
    the others); never the emission of the hit's own non-cached emitter.  With
    ``extra_bounces > 0`` the light reflected after further bounces is added:
    a BSDF-sampled ray leaves the hit, Mitsuba's ``path`` integrator gives the
    radiance along it, and the emission at its first vertex (light the NEE
    above has already counted) is subtracted exactly.
    """
    si = scene.ray_intersect(ray, active)
    hit = si.is_valid()
    L = hit_direct(scene, routing, sampler, si, hit)
    L += routing.cached_emission(scene, si, active)
    if extra_bounces > 0:
        bsdf = si.bsdf(ray)
        bs, weight = bsdf.sample(mi.BSDFContext(), si, sampler.next_1d(hit),
                                 sampler.next_2d(hit), hit)
        follow = hit & (bs.pdf > 0)
        ray_next = si.spawn_ray(si.to_world(bs.wo))
        si_next = scene.ray_intersect(ray_next, follow)
        Le_next = si_next.emitter(scene).eval(si_next, follow)
        L_next, _, _ = path_integrator.sample(scene, sampler, ray_next, None, follow)
        L += dr.select(follow, weight * (L_next - Le_next), 0.0)
    return L, dr.select(hit, si.t, dr.inf), hit


def compute_records(scene: mi.Scene, points: RecordPoints, settings: RecordSettings,
                    seed: int, path_integrator=None, routing: LightRouting | None = None):
    """Compute one irradiance record per entry of ``points``.

    Returns ``(RecordSet, rays)`` where ``rays`` counts the rays cast
    (hemisphere rays plus shadow rays of the hits, plus path rays of extra
    bounces as a lower bound).  ``seed`` must differ between calls that
    should be independent.  ``routing`` says which emitters the records
    gather (default: ``LightRouting(scene)``, the plugin's ``'auto'``).
    """
    routing = routing or LightRouting(scene)
    return _chunked(points, settings, RecordSet, lambda sub, c: _compute_chunk(
        scene, routing, sub, settings, seed * 7919 + c, path_integrator))


def compute_radiance_records(scene: mi.Scene, points: RecordPoints, settings: RecordSettings,
                             order: int, accuracy: float, seed: int, path_integrator=None,
                             routing: LightRouting | None = None):
    """Compute one radiance record (HSH order ``order``) per entry of
    ``points``; ``accuracy`` is the radiance accuracy (for the radius clamp).
    Returns ``(RadianceRecordSet, rays)``."""
    routing = routing or LightRouting(scene)
    return _chunked(points, settings, RadianceRecordSet, lambda sub, c: _radiance_chunk(
        scene, routing, sub, settings, order, accuracy, seed * 7919 + c, path_integrator))


def _chunked(points, settings, kind, compute):
    """Run ``compute(sub_points, chunk_index)`` over chunks of at most
    ``settings.max_lanes`` hemisphere samples and join the results."""
    K = dr.width(points.p)
    chunk = max(1, settings.max_lanes // settings.strat.count)
    parts, rays = [], 0
    for c, start in enumerate(range(0, K, chunk)):
        index = dr.arange(mi.UInt32, min(K, start + chunk) - start) + dr.opaque(mi.UInt32, start)
        sub = RecordPoints(*[None if v is None else dr.gather(type(v), v, index) for v in
                             (points.p, points.n, points.ng, points.footprint, points.R)])
        rec, r = compute(sub, c)
        parts.append(rec)
        rays += r
    return kind.concat(parts), rays


def _jitter(cell_index, seed):
    """Deterministic stratification jitter of one hemisphere sample (a hash of
    its index), so the reduction can re-derive the sample's direction."""
    return mi.Point2f(mi.sample_tea_float32(cell_index, seed, 4),
                      mi.sample_tea_float32(cell_index, seed ^ 0x9E3779B9, 4))


def _cell_direction(j, k, u, M, N):
    """Local direction of the jittered sample in cell (j, k): cosine-distributed,
    ``sin^2 theta = (j + u_x) / M``, ``phi = 2 pi (k + u_y) / N``."""
    sin2 = (mi.Float(j) + u.x) / M
    sin_t, cos_t = dr.safe_sqrt(sin2), dr.safe_sqrt(1.0 - sin2)
    sin_p, cos_p = dr.sincos(dr.two_pi * (mi.Float(k) + u.y) / N)
    return sin_t, cos_t, sin_p, cos_p


def _trace(scene, routing, points, settings, seed, jitter, path_integrator, uniform=False):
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
    sin_t, cos_t, sin_p, cos_p = _cell_direction(j, k, u, M, N)
    if uniform:
        cos_t = 1.0 - (mi.Float(j) + u.x) / M
        sin_t = dr.safe_sqrt(1.0 - cos_t * cos_t)
    d = frame.to_world(mi.Vector3f(sin_t * cos_p, sin_t * sin_p, cos_t))

    L, r, hit = _incident_radiance(scene, routing, sampler, it.spawn_ray(d),
                                   settings.extra_bounces, path_integrator)
    L = mi.Color3f(L)
    dr.eval(L, r)
    hits = int(dr.count(dr.isfinite(r))[0])   # (r is evaluated; hit is not)
    return L, r, K * S + hits * (hit_rays(routing) + settings.extra_bounces)


def _clamp_radius(R, points, settings, accuracy):
    """Clamp ``R`` so that the splat radius a R lies within [min, max] pixels
    (or the radii ``points`` fix)."""
    if points.R is not None:
        return mi.Float(points.R)
    return dr.clip(R, settings.min_radius * points.footprint / accuracy,
                   settings.max_radius * points.footprint / accuracy)


def _compute_chunk(scene, routing, points, settings, seed, path_integrator):
    M, N = settings.strat.M, settings.strat.N
    S = M * N
    seed_u = dr.opaque(mi.UInt32, seed & 0xFFFFFFFF)
    L, r, rays = _trace(scene, routing, points, settings, seed,
                        lambda lane, cell: _jitter(lane, seed_u), path_integrator)

    sums = _reduce_columns(points, L, r, M, N, seed_u)
    dr.eval(*sums)
    # (E, sum 1/r, grad_r, grad_t) per record: sum the N columns of each
    sums = [dr.block_sum(v, N) for v in sums]
    dr.eval(*sums)

    # --------------------------- Record fields ---------------------------
    E = mi.Color3f(sums[0], sums[1], sums[2]) * (dr.pi / S)
    inv_r_sum = sums[3]
    R = dr.select(inv_r_sum > 0, S / inv_r_sum, dr.inf)   # harmonic mean distance
    R = _clamp_radius(R, points, settings, settings.accuracy)
    grad_r = mi.Matrix3f(*sums[4:13])
    grad_t = mi.Matrix3f(*sums[13:22])
    # Limit the translational gradient: |grad_t,c| R <= E_c, so that Eq. (8)
    # changes a record by at most a fraction a of its value inside its sphere
    rows = []
    for c in range(3):
        g = mi.Vector3f(grad_t[c][0], grad_t[c][1], grad_t[c][2])
        scale = dr.minimum(1.0, E[c] / dr.maximum(dr.norm(g) * R, 1e-20))
        rows += [g.x * scale, g.y * scale, g.z * scale]
    grad_t = mi.Matrix3f(*rows)

    records = RecordSet(p=mi.Point3f(points.p), n=mi.Vector3f(points.n), E=E, R=R,
                        grad_r=grad_r, grad_t=grad_t).eval()
    return records, rays


@dr.syntax
def _reduce_columns(points, L, r, M, N, seed_u):
    """Per-column sums of a chunk's samples: irradiance, inverse distances,
    rotational and translational gradient terms.

    One lane per (record, azimuth column k) walks up the column j = 0..M-1,
    so cell (j-1, k) is the previous iteration's value and only cell (j, k-1)
    needs a gather; the sums stay in registers.  Returns 22 arrays of K * N
    entries: E (3), sum of 1/r (1), grad_r (9), grad_t (9), row-major.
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
        sin_t, cos_t, sin_p, cos_p = _cell_direction(j, k, _jitter(idx, seed_u), M, N)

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
        # (pi / S) sum L tan(theta) v_phi
        v_phi = _frame_vector(frame, -sin_p, cos_p)
        gr += _outer(L_j * ((dr.pi / S) * sin_t / dr.maximum(cos_t, 1e-6)), v_phi)
        E += L_j
        inv_r += dr.rcp(r_j)                 # escaped rays: 1 / inf = 0
        L_prev = L_j
        r_prev = r_j
        j += 1

    return [E[0], E[1], E[2], inv_r] + [gr[a][b] for a in range(3) for b in range(3)] \
        + [gt[a][b] for a in range(3) for b in range(3)]


# ----------------------------------------------------------------------------
#                 Radiance records: HSH projection and gradients
# ----------------------------------------------------------------------------

def _radiance_chunk(scene, routing, points, settings, order, accuracy, seed, path_integrator):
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
    K = dr.width(points.p)
    rng = np.random.default_rng(seed & 0x7FFFFFFF)
    u = rng.random((S, 2)).astype(np.float32)           # one jitter pattern per chunk
    ux, uy = mi.Float(u[:, 0]), mi.Float(u[:, 1])
    L, r, rays = _trace(scene, routing, points, settings, seed,
                        lambda lane, cell: mi.Point2f(dr.gather(mi.Float, ux, cell),
                                                      dr.gather(mi.Float, uy, cell)),
                        path_integrator, uniform=True)
    Ln = np.array(L).T.reshape(K, M, N, 3).astype(np.float64)
    rn = np.array(r).reshape(K, M, N).astype(np.float64)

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
    R = np.array(_clamp_radius(mi.Float(R.astype(np.float32)), points, settings, accuracy),
                 np.float64)

    # Gradient limit: |grad lambda_0| R <= lambda_0 per channel
    g0 = np.hypot(grad_s[..., 0], grad_t[..., 0]) * R[:, None]
    lam0 = np.maximum(lam[..., 0], 0.0)
    scale = np.where(g0 > lam0, lam0 / np.maximum(g0, 1e-30), 1.0)[..., None]
    grad_s, grad_t = grad_s * scale, grad_t * scale

    flat = lambda a: mi.Float(np.ascontiguousarray(a.transpose(0, 2, 1), np.float32).ravel())  # noqa: E731
    records = RadianceRecordSet(order, mi.Point3f(points.p), mi.Vector3f(points.n),
                                mi.Float(R.astype(np.float32)), flat(lam), flat(grad_s),
                                flat(grad_t)).eval()
    return records, rays
