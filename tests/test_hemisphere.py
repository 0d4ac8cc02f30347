"""Record computation: gradients against finite differences of the record
estimator, and the gradient limit."""

import mitsuba as mi
import numpy as np
import pytest

from conftest import cornell, splat_integrator
from mi_splat.hemisphere import RecordPoints, RecordSettings, Stratification
from mi_splat.hemisphere import GRADIENT_LIMIT
from mi_splat.irradiance_records import compute_records
from mi_splat.radiance_records import compute_radiance_records

T = mi.ScalarTransform4f


@pytest.fixture(scope='module')
def wall_scene():
    """A floor (y = 0) beside a coloured wall (x = 1) lit by a point light:
    the floor's indirect irradiance grows towards the wall and when its
    normal tilts towards the wall."""
    return mi.load_dict({
        'type': 'scene',
        'floor': {'type': 'rectangle', 'to_world': T().rotate([1, 0, 0], -90).scale(5),
                  'bsdf': {'type': 'diffuse'}},
        'wall': {'type': 'rectangle',
                 'to_world': T().translate([1, 0.5, 0]).rotate([0, 1, 0], -90).scale([2, 0.5, 2]),
                 'bsdf': {'type': 'diffuse',
                          'reflectance': {'type': 'rgb', 'value': [0.8, 0.5, 0.2]}}},
        'light': {'type': 'point', 'position': [0.3, 1.0, 0.0],
                  'intensity': {'type': 'rgb', 'value': 5.0}}})


# Screen-space clamping is neutralised (footprint 1, a = 1) except for a
# maximum R of 0.3, which keeps the gradient limit |grad_t| R <= 2 E inactive.
SETTINGS = RecordSettings(Stratification(64, 128), min_radius=1e-6, max_radius=0.3)


def record(scene, p, n, seed):
    pts = RecordPoints(mi.Point3f(*map(float, p)), mi.Vector3f(*map(float, n)),
                       mi.Vector3f(0, 1, 0), mi.Float(1.0))
    return compute_records(scene, pts, SETTINGS, 1.0, seed)[0].to_numpy()


def test_gradients_match_finite_differences(wall_scene):
    """Same seed = same stratified jitter (common random numbers), so the
    central differences of E differentiate the estimator itself."""
    p0, n0, h = np.array([0.2, 0.0, 0.3]), np.array([0.0, 1.0, 0.0]), 0.03
    tangent = [np.array([1.0, 0, 0]), np.array([0, 0, 1.0])]
    grad_t, grad_r, fd_t, fd_r = [], [], [], []
    for seed in range(16):
        base = record(wall_scene, p0, n0, seed)
        assert np.all(np.linalg.norm(base['grad_t'][0], axis=1) * base['R'][0]
                      < base['E'][0])  # the limit does not interfere
        grad_t.append(base['grad_t'][0][:, [0, 2]])
        grad_r.append(base['grad_r'][0][:, [0, 2]])
        ft, fr = [], []
        for a in tangent:
            E = lambda p, n: record(wall_scene, p, n, seed)['E'][0]
            ft.append((E(p0 + h * a, n0) - E(p0 - h * a, n0)) / (2 * h))
            # rotate the normal about the tangent axis a by +-h:
            # (n_k x n) . grad_r = h a . grad_r
            rot = lambda s: (n0 + s * np.cross(a, n0)) / np.linalg.norm(n0 + s * np.cross(a, n0))
            fr.append((E(p0, rot(h)) - E(p0, rot(-h))) / (2 * h))
        fd_t.append(np.array(ft).T)
        fd_r.append(np.array(fr).T)
    for analytic, fd in ((grad_t, fd_t), (grad_r, fd_r)):
        g, f = np.mean(analytic, 0), np.mean(fd, 0)
        assert np.linalg.norm(f[0]) > 0.1           # a real gradient to compare
        rel = np.linalg.norm(g - f, axis=1) / np.linalg.norm(f, axis=1)
        assert np.all(rel < 0.06), (g, f)


def test_radiance_gradients_match_finite_differences(wall_scene):
    """The translational gradients of the HSH coefficients (Ward-Heckbert's
    wall terms weighted by H_i) against central differences of the
    coefficients themselves, common random numbers (same seed = same jitter
    pattern), along the record's tangent axes."""
    p0, n0, h = np.array([0.2, 0.0, 0.3]), np.array([0.0, 1.0, 0.0]), 0.03
    f = mi.Frame3f(mi.Vector3f(*map(float, n0)))
    axes = [np.array(f.s).ravel(), np.array(f.t).ravel()]

    def coeffs(p, seed):
        pts = RecordPoints(mi.Point3f(*map(float, p)), mi.Vector3f(*map(float, n0)),
                           mi.Vector3f(0, 1, 0), mi.Float(1.0))
        return compute_radiance_records(wall_scene, pts, SETTINGS, 3, 1.0, seed)[0].to_numpy()
    analytic, fd = [], []
    for seed in range(8):
        base = coeffs(p0, seed)
        analytic.append(np.stack([base['grad_s'][0], base['grad_t'][0]]))   # (2, 9, 3)
        fd.append(np.stack([(coeffs(p0 + h * a, seed)['L'][0] - coeffs(p0 - h * a, seed)['L'][0])
                            / (2 * h) for a in axes]))
    g, d = np.mean(analytic, 0)[:, :4], np.mean(fd, 0)[:, :4]   # bands 0 and 1
    assert np.linalg.norm(d) > 0.1                    # a real gradient to compare
    assert np.linalg.norm(g - d) < 0.1 * np.linalg.norm(d), (g[..., 0], d[..., 0])


def test_gradient_limit():
    """|grad_t,c| R <= GRADIENT_LIMIT E_c for every record (Eq. 8 changes a
    record by at most GRADIENT_LIMIT a within its reach), and the limit binds
    at some records (the Cornell box's corners)."""
    integ = splat_integrator(accuracy=0.2, hemisphere_samples=128, min_radius=2,
                             max_radius=10)
    scene = cornell(48)
    mi.render(scene, integrator=integ, spp=1)
    rec = integ.cache.to_numpy()
    lhs = np.linalg.norm(rec['grad_t'], axis=2) * rec['R'][:, None]
    bound = GRADIENT_LIMIT * rec['E']
    assert np.all(lhs <= bound * (1 + 1e-4) + 1e-7)
    assert np.any((lhs >= bound * 0.999) & (rec['E'] > 0))
    assert np.all(np.isfinite(rec['R'])) and np.all(rec['R'] > 0)


def test_radius_clamped_to_pixel_bounds(wall_scene):
    """a R_k lies within [min_radius, max_radius] pixel footprints."""
    settings = RecordSettings(Stratification(8, 16), min_radius=2, max_radius=10)
    x = np.linspace(-0.9, 0.995, 64)
    pts = RecordPoints(mi.Point3f(mi.Float(x), 0.0, 0.0), mi.Vector3f(0, 1, 0),
                       mi.Vector3f(0, 1, 0), mi.Float(np.full(64, 0.05)))
    R = compute_records(wall_scene, pts, settings, 0.5, seed=1)[0].to_numpy()['R']
    aR_pixels = 0.5 * R / 0.05
    assert np.all(aR_pixels >= 2 - 1e-4) and np.all(aR_pixels <= 10 + 1e-4)
    assert aR_pixels.min() == pytest.approx(2)      # near the wall: clamped
    assert aR_pixels.max() > 2


def test_recomputed_records_keep_their_reach():
    """The error budget's recomputation (more rays at the same records)
    keeps positions, normals, radii and ``sector_bound``'s reaches, so that
    the records cover exactly the same samples; only E and the gradients
    change."""
    scene = cornell(32)
    integ = splat_integrator(accuracy=0.3)
    mi.render(scene, integrator=integ, spp=1)
    before = integ.cache.to_numpy()
    after = integ.recompute_records(scene, 2048)[0].to_numpy()
    assert np.isfinite(before['near']).any()
    for k in ('p', 'n', 'R', 'near'):
        np.testing.assert_array_equal(after[k], before[k])
    assert not np.array_equal(after['E'], before['E'])


def test_harmonic_mean_distance_under_a_ceiling():
    """A radiance record on a floor under a ceiling at height 1: R_k is the
    harmonic mean distance (Ward 1988; irradiance records use their Hessian
    length instead), r = h / cos(theta) under its equal-solid-angle rays, so
    1 / E[cos] = 2 (analytic)."""
    expected = 2.0
    scene = mi.load_dict({
        'type': 'scene',
        'ceiling': {'type': 'rectangle',
                    'to_world': T().translate([0, 1, 0]).rotate([1, 0, 0], 90).scale(1e4),
                    'bsdf': {'type': 'diffuse'}},
        'light': {'type': 'point', 'position': [0, 0.5, 0]}})
    settings = RecordSettings(Stratification(32, 64), min_radius=1e-6, max_radius=1e6)
    pts = RecordPoints(mi.Point3f(0, 0, 0), mi.Vector3f(0, 1, 0), mi.Vector3f(0, 1, 0),
                       mi.Float(1.0))
    R = compute_radiance_records(scene, pts, settings, 2, 1.0, seed=3)[0].to_numpy()['R'][0]
    assert R == pytest.approx(expected, rel=2e-3)


def test_grazing_bound_keeps_records_short_of_contacts(wall_scene):
    """``grazing_bound``: a floor record's R_k (its reach at a = 1) stays within the
    nearest surface its grazing rays meet, here the wall's foot at distance
    d (a soft minimum over the rays below 45 degrees: at most the nearest
    hit, at least half of it for these ray counts), where the harmonic mean
    alone lets the sphere cross the wall; on an open floor, where every
    grazing ray escapes, it changes nothing."""
    import dataclasses
    x = np.array([-0.5, 0.0, 0.5, 0.8])
    d = 1.0 - x                                      # to the wall at x = 1
    settings = RecordSettings(Stratification(16, 32), min_radius=1e-4, max_radius=1e4)
    bounded = dataclasses.replace(settings, grazing_bound=1.0)

    def radii(scene, s, px):
        n = len(px)
        pts = RecordPoints(mi.Point3f(mi.Float(px), 0.0, 0.0), mi.Vector3f(0, 1, 0),
                           mi.Vector3f(0, 1, 0), mi.Float(np.full(n, 0.01)))
        return compute_records(scene, pts, s, 1.0, seed=3)[0].to_numpy()['R']
    free, near = radii(wall_scene, settings, x), radii(wall_scene, bounded, x)
    assert np.all(free > d)                          # the harmonic mean crosses the wall
    assert np.all(near <= 1.1 * d) and np.all(near >= 0.45 * d)
    # a floor under a small ceiling patch: the rays that hit meet it high
    # above the horizon (finite harmonic mean), every grazing ray escapes
    floor = mi.load_dict({'type': 'scene', 'floor': {
        'type': 'rectangle', 'to_world': T().rotate([1, 0, 0], -90).scale(50),
        'bsdf': {'type': 'diffuse'}}, 'patch': {
        'type': 'rectangle', 'to_world': T().translate([0, 1, 0]).rotate([1, 0, 0], 90).scale(0.4),
        'bsdf': {'type': 'diffuse'}}, 'sky': {'type': 'constant'}})
    px = np.array([0.0, 0.05])
    open_free = radii(floor, settings, px)
    assert np.all(open_free < 50)                    # set by the patch, not the bounds
    assert np.array_equal(open_free, radii(floor, bounded, px))


def test_sector_bound_stops_records_at_the_wall_only(wall_scene):
    """``sector_bound``: a floor record's reach toward the wall's foot (the
    azimuth sector of +x) is the distance d to it (soft minimum, between
    0.45 d and 1.1 d as for ``grazing_bound``); in every sector that faces
    away from the wall its grazing rays escape and the reach is unbounded;
    R_k itself is untouched (the reaches apply after the clamps)."""
    import dataclasses
    from mi_splat.records import SECTORS
    x = np.array([-0.5, 0.0, 0.5, 0.8])
    d = 1.0 - x
    settings = RecordSettings(Stratification(16, 32), min_radius=1e-4, max_radius=1e4)
    sectored = dataclasses.replace(settings, sector_bound=1.0)
    n = len(x)
    pts = RecordPoints(mi.Point3f(mi.Float(x), 0.0, 0.0), mi.Vector3f(0, 1, 0),
                       mi.Vector3f(0, 1, 0), mi.Float(np.full(n, 0.01)))
    plain = compute_records(wall_scene, pts, settings, 1.0, seed=3)[0].to_numpy()
    rec = compute_records(wall_scene, pts, sectored, 1.0, seed=3)[0].to_numpy()
    assert 'near' not in plain and rec['near'].shape == (n, SECTORS)
    np.testing.assert_array_equal(rec['R'], plain['R'])
    frame = mi.Frame3f(mi.Vector3f(0, 1, 0))
    s, t = np.array(frame.s).ravel(), np.array(frame.t).ravel()
    centre = 2 * np.pi * (np.arange(SECTORS) + 0.5) / SECTORS
    direction = np.cos(centre)[:, None] * s + np.sin(centre)[:, None] * t
    toward = int(np.argmax(direction[:, 0]))          # the sector nearest +x
    assert np.all(rec['near'][:, toward] <= 1.1 * d / np.cos(np.pi / SECTORS))
    assert np.all(rec['near'][:, toward] >= 0.45 * d)
    away = direction[:, 0] < -np.sin(np.pi / SECTORS)  # wholly in the -x half
    assert away.sum() >= SECTORS // 2 - 1
    assert np.all(np.isinf(rec['near'][:, away]))


def test_rotational_gradient_stays_bounded_at_the_horizon():
    """Under a uniform sky every ray brings the same radiance, so tilting a
    floor record's normal changes nothing to first order: the rotational
    gradient is zero but for the stratification's noise.  Its estimator
    weighs each ray by its ring's mean tan(theta); a ray's own tan is
    unbounded in the last ring (cos(theta) -> 0), where one sample made the
    gradient of a sun-and-sky Sponza record 3,500 times its irradiance."""
    from test_lights import plane_under_sky
    scene = plane_under_sky()
    K = 256
    rng = np.random.default_rng(2)
    xy = rng.uniform(-5, 5, (K, 2))
    pts = RecordPoints(mi.Point3f(mi.Float(xy[:, 0]), mi.Float(xy[:, 1]), 0.0),
                       mi.Vector3f(0, 0, 1), mi.Vector3f(0, 0, 1), mi.Float(np.full(K, 0.01)))
    settings = RecordSettings(Stratification.of(1024), min_radius=1e-4, max_radius=1e4)
    rec = compute_records(scene, pts, settings, 1.0, seed=11)[0].to_numpy()
    ratio = np.linalg.norm(rec['grad_r'][:, 0], axis=1) / rec['E'][:, 0]
    assert np.all(ratio < 0.1), ratio.max()          # (the rays' own tan: 0.53)


def _disk_shadow_irradiance(x, centre, radius, height):
    """Irradiance at floor point ``x`` (2D) under a unit uniform sky with a
    black disk (``centre``, ``radius``) parallel to the floor at ``height``:
    pi (1 - F), F the view factor from a floor element to the disk (the
    closed form for a parallel disk off its axis, offset a:
    F = (1 - (h^2 + a^2 - rho^2) / sqrt((h^2 + a^2 + rho^2)^2 - 4 rho^2 a^2)) / 2)."""
    a2, h2, r2 = np.sum((np.asarray(x) - centre) ** 2), height ** 2, radius ** 2
    F = 0.5 * (1 - (h2 + a2 - r2) / np.sqrt((h2 + a2 + r2) ** 2 - 4 * r2 * a2))
    return np.pi * (1 - F)


@pytest.mark.parametrize('centre, radius, height, upper', [
    ((0.0, 0.0), 0.5, 1.0, 3),       # overhead: the shadow's centre, curvature only
    ((1.0, 0.0), 0.5, 0.5, 3),       # beside: gradient and curvature
    ((0.6, 0.0), 0.5, 0.2, 3),       # near the edge of a low occluder (lambda 34)
    ((2.0, 0.0), 1.0, 0.3, 3),       # far beside a low one (lambda 0.24)
    ((0.0, 0.0), 0.2, 1.0, 20)])     # small and far: the walls' bound over-estimates
def test_hessian_length_follows_the_irradiance_curvature(centre, radius, height, upper):
    """``radius='hessian'``: R_k = sqrt(2 E / lambda) with lambda the record's
    estimate of its irradiance's largest second derivative in the tangent
    plane (the first-order extrapolation's error |x^T H x| / 2 reaches E at
    R_k).  Under a uniform sky with a black disk above, lambda from the
    records' rays (16 x 32, the default) is within a factor of 3 of the
    Hessian of the exact irradiance (finite differences of the closed form)
    over occluders whose curvature differs by 140x, and never below a third
    of it; for an occluder small against its distance the walls' bound is
    loose (conservative: smaller records).  The harmonic mean distance does
    not see the light at all: it is the same under a disk in any sky."""
    c = np.array(centre)
    scene = mi.load_dict({
        'type': 'scene',
        'disk': {'type': 'disk', 'bsdf': {'type': 'diffuse', 'reflectance': 0.0},
                 'to_world': T().translate([c[0], height, c[1]]).rotate([1, 0, 0], 90)
                 .scale(radius)},
        'sky': {'type': 'constant', 'radiance': 1.0}})
    K = 64                                    # (records at one point: the noise averages out)
    pts = RecordPoints(mi.Point3f(mi.Float(np.zeros(K)), 0.0, 0.0), mi.Vector3f(0, 1, 0),
                       mi.Vector3f(0, 1, 0), mi.Float(np.ones(K)))
    settings = RecordSettings(Stratification.of(512), min_radius=1e-6, max_radius=1e6,
                              hessian_scale=1.0)
    rec = compute_records(scene, pts, settings, 1.0, seed=5)[0].to_numpy()
    E = rec['E'][:, 0]
    lam = np.mean(2 * E / rec['R'] ** 2)
    f = lambda dx, dy: _disk_shadow_irradiance((dx, dy), c, radius, height)  # noqa: E731
    e = 0.01 * height
    f0 = f(0, 0)
    hxx = (f(e, 0) - 2 * f0 + f(-e, 0)) / e ** 2
    hyy = (f(0, e) - 2 * f0 + f(0, -e)) / e ** 2
    hxy = (f(e, e) - f(e, -e) - f(-e, e) + f(-e, -e)) / (4 * e ** 2)
    exact = np.abs(np.linalg.eigvalsh([[hxx, hxy], [hxy, hyy]])).max()
    assert np.mean(E) == pytest.approx(f0, rel=0.02)
    assert 1 / 3 < lam / exact < upper, (lam, exact)
