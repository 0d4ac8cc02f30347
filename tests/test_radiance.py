"""Radiance caching on glossy surfaces: an analytic closed glossy sphere,
the radiance splat against a brute-force NumPy gather (tilted pairs
included), what a diffuse-only scene does, traced near-mirrors, and the
phong BSDF."""

import math

import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

import mi_splat
from conftest import centre_camera, cornell, splat_integrator
from mi_splat import brdf, gbuffer, hsh, radiance_splat, splat
from mi_splat.gbuffer import SampleGrid

KD, KS, EXP, LE = 0.3, 0.4, 10.0, 1.0


def glossy_sphere(res=24, exponent=EXP):
    """Camera at the centre of a closed sphere that emits LE inwards and
    reflects with a Phong BSDF."""
    return mi.load_dict({
        'type': 'scene',
        'sphere': {'type': 'sphere', 'radius': 1.0, 'flip_normals': True,
                   'bsdf': {'type': 'phong', 'exponent': exponent, 'diffuse_reflectance': KD,
                            'specular_reflectance': KS},
                   'emitter': {'type': 'area', 'radiance': {'type': 'rgb', 'value': LE}}},
        'sensor': centre_camera(res)})


def sphere_solution():
    """Radiance arriving at a wall point from polar angle theta is LE times
    the Phong albedo at that angle (the chord meets both ends at the same
    angle): L_in(theta) = LE (KD + KS a_s(theta)).  Returns theta nodes,
    weights, L_in and the glossy and diffuse light reflected towards the
    centre (normal incidence)."""
    g, gw = np.polynomial.legendre.leggauss(160)
    th, wth = 0.25 * math.pi * (g + 1), 0.25 * math.pi * gw
    d, w = hsh.quadrature(160, 320)
    a_s = np.array([np.sum(w * (EXP + 2) / (2 * math.pi) * d[:, 2] * np.maximum(
        d @ np.array([-math.sin(t), 0.0, math.cos(t)]), 0.0) ** EXP) for t in th])
    L_in = LE * (KD + KS * a_s)
    ring = wth * 2 * math.pi * np.sin(th)                 # solid angle per node
    glossy = np.sum(ring * np.cos(th) * L_in * KS * (EXP + 2) / (2 * math.pi) * np.cos(th) ** EXP)
    diffuse = np.sum(ring * np.cos(th) * L_in) * KD / math.pi
    return th, ring, L_in, glossy, diffuse


@pytest.fixture(scope='module')
def sphere_render():
    integ = splat_integrator(emitter_samples=8, hemisphere_samples=2048)
    scene = glossy_sphere()
    layers = integ.render_layers(scene, spp=4)
    return integ, layers, scene


def test_closed_glossy_sphere(sphere_render):
    """Glossy and diffuse indirect light inside the sphere match the 1D
    quadrature of the exact solution (curved surface: every record reaches
    its neighbours through the tilt)."""
    integ, layers, _ = sphere_render
    _, _, _, glossy, diffuse = sphere_solution()
    assert integ.stats['harmonics']['tilted_pairs'] > integ.stats['harmonics']['flat_pairs']
    assert layers['glossy'].mean() == pytest.approx(glossy, rel=0.02)
    assert (layers['indirect'] - layers['glossy']).mean() == pytest.approx(diffuse, rel=0.02)
    # Per pixel: the records' own Monte Carlo noise (measured: 3% rms, 13% worst)
    rel = layers['glossy'] / glossy - 1
    assert np.sqrt(np.mean(rel ** 2)) < 0.05 and np.abs(rel).max() < 0.2


def test_sphere_records_hold_the_incoming_radiance(sphere_render):
    """The records' coefficients are the projection of L_in(theta): zonal
    (m = 0) terms as integrated, the rest near zero."""
    integ, _, _ = sphere_render
    th, ring, L_in, _, _ = sphere_solution()
    rec = integ.radiance_cache.to_numpy()
    order = int(rec['order'])
    lam = rec['L'][..., 0]
    dirs = np.stack([np.sin(th), 0 * th, np.cos(th)], -1)
    B = hsh.basis_np(order, dirs)
    _, ms = hsh.lm(order)
    for l in range(3):
        i = hsh.index(l, 0)
        assert float(lam[:, i].mean()) == pytest.approx(np.sum(ring * L_in * B[:, i]),
                                                        abs=0.01 * float(lam[:, 0].mean()))
    assert np.abs(lam[:, ms != 0].mean(0)).max() < 0.01 * lam[:, 0].mean()


def test_radiance_splat_equals_bruteforce_gather(sphere_render):
    """The splat kernel (flat and tilted pairs) equals a float64 NumPy gather
    over every record at a subset of samples: Eq. (2)/(3) weights, gradient
    extrapolation, exact ZYZ rotation with the computed tilt matrix, the
    BRDF table turned to the view azimuth (Eq. 9)."""
    integ, _, scene = sphere_render
    sensor = scene.sensors()[0]
    grid = SampleGrid.centres(sensor.film())
    gb = gbuffer.build(scene, sensor, None, grid, centered=True, materials=integ.materials)
    a = integ.radiance_accuracy
    buf = splat.SplatBuffer(grid.count)
    records = integ.radiance_cache.records
    work = radiance_splat.splat_radiance(records, splat.SplatTarget.of(gb, sensor, grid), buf,
                                         splat.Weighting(a), integ.materials)
    assert work.tilted > 0
    kernel = np.array(buf.normalized()).T

    rec = records.to_numpy()
    order = int(rec['order'])
    frames = mi.Frame3f(records.n)
    Fk = np.stack([np.array(frames.s).T, np.array(frames.t).T, np.array(frames.n).T], 1)
    G = gb.to_numpy()
    table = np.array(integ.materials.tables, np.float64).reshape(1, brdf.BINS, -1, 3)
    ls, ms = brdf.lm_cos(order)
    rng = np.random.default_rng(0)
    checked = 0
    for s in rng.choice(grid.count, 24, replace=False):
        p, n, wo = G['p'][s], G['n'][s], -G['d'][s]
        dist = np.linalg.norm(p - rec['p'], axis=1) / rec['R']
        w = 1.0 / np.maximum(dist + np.linalg.norm(n - rec['n'], axis=1) * math.sqrt(0.5),
                             1.0 / splat.W_MAX)
        front = np.einsum('kj,kj->k', p - rec['p'], 0.5 * (n + rec['n'])) \
            < -splat.BEHIND_TOLERANCE * a * rec['R']
        ok = (w >= 1 / a) & ~front
        fp = mi.Frame3f(mi.Vector3f(*map(float, n)))
        Fp = np.array([np.array(fp.s).ravel(), np.array(fp.t).ravel(), np.array(fp.n).ravel()])
        wl = Fp @ wo
        t = min(max(wl[2] * (brdf.BINS - 1), 0.0), brdf.BINS - 1.0)
        b0 = min(int(t), brdf.BINS - 2)
        c0 = (1 - (t - b0)) * table[0, b0] + (t - b0) * table[0, b0 + 1]
        phi = math.atan2(wl[1], wl[0])
        c = np.zeros((order * order, 3))
        for q, (l, m) in enumerate(zip(ls, ms)):
            c[hsh.index(l, m)] = c0[q] * (math.cos(m * phi) if m else 1.0)
            if m:
                c[hsh.index(l, -m)] = c0[q] * math.sin(m * phi)
        num, den = np.zeros(3), 0.0
        for k in np.flatnonzero(ok):
            d = Fk[k] @ (p - rec['p'][k])
            lam = rec['L'][k] + rec['grad_s'][k] * d[0] + rec['grad_t'][k] * d[1]
            lam_p = hsh.rotate(lam, Fk[k], Fp)
            num += w[k] * np.maximum(np.sum(c * lam_p, axis=0), 0.0)
            den += w[k]
        if den > 0:
            checked += 1
            np.testing.assert_allclose(kernel[s], num / den, rtol=0.01, atol=1e-4)
    assert checked >= 12


def test_radiance_cache_save_load(sphere_render, tmp_path):
    """Saved and loaded caches splat the same glossy light, adding no records."""
    integ, layers, scene = sphere_render
    integ.cache.save(tmp_path / 'irradiance.npz')
    integ.radiance_cache.save(tmp_path / 'radiance.npz')
    fresh = splat_integrator(**integ.parameters())
    with fresh.bound(scene):      # the records belong to this scene
        pass
    fresh.cache = mi_splat.RecordCache.load(tmp_path / 'irradiance.npz')
    fresh.radiance_cache = mi_splat.RadianceCache.load(tmp_path / 'radiance.npz')
    again = fresh.render_layers(scene, spp=4, names=('glossy',))
    assert fresh.stats['new_radiance_records'] == 0 and fresh.stats['new_records'] == 0
    np.testing.assert_allclose(again['glossy'], layers['glossy'], rtol=1e-4, atol=1e-6)


def test_diffuse_scene_does_no_harmonics_work():
    integ = splat_integrator(accuracy=0.3, hemisphere_samples=64)
    mi.render(cornell(32), integrator=integ, spp=1)
    h = integ.stats['harmonics']
    assert h['materials'] == [] and h['coefficients'] == 0 and h['candidate_pairs'] == 0
    assert integ.stats['radiance_records'] == 0 and len(integ.radiance_cache) == 0
    assert integ.stats['seconds']['radiance_records'] == 0.0
    assert integ.stats['seconds']['radiance_splat'] == 0.0


def test_near_mirror_is_traced():
    """A lobe too sharp for max_hsh_order is traced, not blurred: no radiance
    records, and its glossy indirect light matches path tracing."""
    scene = glossy_sphere(16, exponent=3000.0)
    integ = splat_integrator(emitter_samples=4, hemisphere_samples=256, trace_samples=4)
    # (16 spp: at 4 the direct light of so sharp a lobe varies by 2-4% from
    # seed to seed)
    layers = integ.render_layers(scene, spp=16)
    (m,) = integ.stats['harmonics']['materials']
    assert m['mode'] == 'traced' and integ.stats['radiance_records'] == 0
    assert np.all(np.isfinite(layers['rgb'])) and layers['rgb'].min() >= 0
    # A mirror-like lobe at normal incidence reflects L_in(0) = LE (KD + KS a_s(0)) ~ KS L_in
    path = np.array(mi.render(scene, integrator=mi.load_dict({'type': 'path', 'max_depth': 3}),
                              spp=256))
    assert layers['rgb'].mean() == pytest.approx(path.mean(), rel=0.02)
    # and pixel by pixel, against a 4096-spp `path`: at most a fifth of the
    # error of `path` at 64 spp (measured: 0.11; the traced light 10% off on
    # half the sphere, which the mean hardly shows, gives 0.40)
    integ = mi.load_dict({'type': 'path', 'max_depth': 3})
    ref = np.array(mi.render(scene, integrator=integ, spp=4096, seed=9))
    same = np.array(mi.render(scene, integrator=integ, spp=64, seed=5))
    err = lambda img: np.mean((img - ref) ** 2 / (ref ** 2 + 1e-2))   # noqa: E731
    assert err(layers['rgb']) <= 0.2 * err(same), (err(layers['rgb']), err(same))


@pytest.mark.parametrize('params, match', [
    ({'radiance_accuracy': 0.0}, 'radiance_accuracy'),
    ({'radiance_accuracy': 2.0}, 'radiance_accuracy'),
    ({'hsh_order': 0}, 'hsh_order'),
    ({'hsh_order': 'high'}, 'hsh_order'),
    ({'hsh_order': 25}, 'hsh_order'),
    ({'max_hsh_order': 0}, 'max_hsh_order'),
    ({'trace_samples': 0}, 'trace_samples'),
])
def test_invalid_radiance_parameters(params, match):
    with pytest.raises(Exception, match=match):
        splat_integrator(**params)


# ----------------------------------------------------------------------------
#                                  phong
# ----------------------------------------------------------------------------

@pytest.mark.parametrize('exponent', [1.0, 20.0, 60.0])
@pytest.mark.parametrize('wi', [[0, 0, 1], [0.6, 0, 0.8], [0.9, 0.2, 0.39]])
def test_phong_sampling_chi2(exponent, wi):
    from mitsuba.python.chi2 import BSDFAdapter, ChiSquareTest, SphericalDomain
    wi = dr.normalize(mi.ScalarVector3f(wi))
    sample, pdf = BSDFAdapter('phong', {'type': 'phong', 'exponent': exponent,
                                        'diffuse_reflectance': 0.3,
                                        'specular_reflectance': 0.5}, wi=wi)
    test = ChiSquareTest(domain=SphericalDomain(), sample_func=sample, pdf_func=pdf,
                         sample_dim=3, sample_count=200_000)
    assert test.run(), test.messages


def test_phong_energy_and_weights():
    """Albedo at normal incidence is exactly kd + ks (the lobe is normalised);
    sample weights equal eval / pdf."""
    b = mi.load_dict({'type': 'phong', 'exponent': 20.0, 'diffuse_reflectance': 0.3,
                      'specular_reflectance': 0.6})
    n = 1 << 18
    si = dr.zeros(mi.SurfaceInteraction3f, n)
    si.wi = mi.Vector3f(0, 0, 1)
    sampler = mi.load_dict({'type': 'independent'})
    sampler.seed(0, n)
    bs, weight = b.sample(mi.BSDFContext(), si, sampler.next_1d(), sampler.next_2d())
    albedo = np.array(weight).mean(axis=1)
    assert albedo == pytest.approx([0.9] * 3, rel=0.01)
    f, pdf = b.eval_pdf(mi.BSDFContext(), si, bs.wo)
    ok = np.array(pdf) > 0
    np.testing.assert_allclose((np.array(f) / np.maximum(np.array(pdf), 1e-30))[:, ok],
                               np.array(weight)[:, ok], rtol=1e-4)


@pytest.mark.parametrize('params, match', [
    ({'exponent': -1.0}, 'exponent'),
    ({'diffuse_reflectance': 0.7, 'specular_reflectance': 0.5}, 'exceeds 1'),
    ({'specular_reflectance': -0.1}, 'specular_reflectance'),
])
def test_phong_rejects_bad_parameters(params, match):
    with pytest.raises(Exception, match=match):
        mi.load_dict({'type': 'phong', **params})
