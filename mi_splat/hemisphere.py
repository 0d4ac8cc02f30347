"""Record computation: stratified hemisphere sampling at a batch of points.

For each new record the hemisphere above ``p_k`` is split into ``M`` x ``N``
cells of equal projected solid angle (Ward and Heckbert 1992): cell (j, k)
spans ``sin^2(theta) in [j/M, (j+1)/M]`` and ``phi in [2 pi k/N, 2 pi (k+1)/N]``,
and one jittered, cosine-distributed ray is cast in each.  The radiance a
sample brings is the *direct* light reflected at its hit point (next-event
estimation): the record then holds first-bounce indirect irradiance.  Neither
the hit's own emission nor the environment seen by escaping rays is counted:
direct lighting already accounts for both.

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

from .direct import reflected_direct
from .records import RecordSet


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
    normal (for ray offsets) and the pixel footprint at that point."""
    p: mi.Point3f
    n: mi.Vector3f
    ng: mi.Vector3f
    footprint: mi.Float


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


def _incident_radiance(scene, sampler, ray, extra_bounces, path_integrator):
    """Radiance arriving along hemisphere rays, *excluding* emission at the hit.

    First bounce: direct light reflected at the hit (NEE).  With
    ``extra_bounces > 0`` the light reflected after further bounces is added:
    a BSDF-sampled ray leaves the hit, Mitsuba's ``path`` integrator gives the
    radiance along it, and the emission at its first vertex (light the NEE
    above has already counted) is subtracted exactly.
    """
    si = scene.ray_intersect(ray)
    hit = si.is_valid()
    L = reflected_direct(scene, sampler, si, 1, 0, hit)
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
                    seed: int, path_integrator=None):
    """Compute one record per entry of ``points``.

    Returns ``(RecordSet, rays)`` where ``rays`` counts the rays cast
    (hemisphere rays plus shadow rays of the hits, plus path rays of extra
    bounces as a lower bound).  ``seed`` must differ between calls that
    should be independent.
    """
    K = dr.width(points.p)
    S = settings.strat.count
    chunk = max(1, settings.max_lanes // S)
    parts, rays = [], 0
    for c, start in enumerate(range(0, K, chunk)):
        index = dr.arange(mi.UInt32, min(K, start + chunk) - start) + dr.opaque(mi.UInt32, start)
        sub = RecordPoints(*[dr.gather(type(v), v, index) for v in
                             (points.p, points.n, points.ng, points.footprint)])
        rec, r = _compute_chunk(scene, sub, settings, seed * 7919 + c, path_integrator)
        parts.append(rec)
        rays += r
    return RecordSet.concat(parts), rays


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


def _compute_chunk(scene, points, settings, seed, path_integrator):
    M, N = settings.strat.M, settings.strat.N
    S = M * N
    K = dr.width(points.p)
    seed_u = dr.opaque(mi.UInt32, seed & 0xFFFFFFFF)
    sampler = mi.load_dict({'type': 'independent'})
    sampler.seed(seed_u, K * S)

    # ------------------- Stratified hemisphere rays -------------------
    # Sample (record, j, k) lives at lane record * S + j * N + k.
    lane = dr.arange(mi.UInt32, K * S)
    rec = lane // S
    cell = lane - rec * S
    j = cell // N
    k = cell - j * N
    frame = mi.Frame3f(dr.gather(mi.Vector3f, points.n, rec))
    it = dr.zeros(mi.Interaction3f, K * S)
    it.p = dr.gather(mi.Point3f, points.p, rec)
    it.n = dr.gather(mi.Vector3f, points.ng, rec)
    sin_t, cos_t, sin_p, cos_p = _cell_direction(j, k, _jitter(lane, seed_u), M, N)
    d = frame.to_world(mi.Vector3f(sin_t * cos_p, sin_t * sin_p, cos_t))

    L, r, hit = _incident_radiance(scene, sampler, it.spawn_ray(d),
                                   settings.extra_bounces, path_integrator)
    L = mi.Color3f(L)
    dr.eval(L, r)
    hits = int(dr.count(dr.isfinite(r))[0])   # (r is evaluated; hit is not)
    rays = K * S + hits * (1 + settings.extra_bounces)

    sums = _reduce_columns(points, L, r, M, N, seed_u)
    dr.eval(*sums)
    # (E, sum 1/r, grad_r, grad_t) per record: sum the N columns of each
    sums = [dr.block_sum(v, N) for v in sums]
    dr.eval(*sums)

    # --------------------------- Record fields ---------------------------
    E = mi.Color3f(sums[0], sums[1], sums[2]) * (dr.pi / S)
    inv_r_sum = sums[3]
    R = dr.select(inv_r_sum > 0, S / inv_r_sum, dr.inf)   # harmonic mean distance
    # Clamp so that the splat radius a R lies within [min, max] pixels
    a = settings.accuracy
    R = dr.clip(R, settings.min_radius * points.footprint / a,
                settings.max_radius * points.footprint / a)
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
