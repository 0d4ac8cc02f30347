"""Every Mitsuba BSDF plugin that loads in RGB, against `path` at the same
depth, in two places: a sphere of that BSDF on a diffuse floor before a
coloured wall, under a uniform sky (through the cache) and a point light
(exact); and a sphere on the floor of Mitsuba's Cornell box (its area
light sampled); both at the paper's max_depth 3.  (At max_depth 6 every
BSDF's kernels carry Mitsuba's path beyond the cached bounce: a principled
sphere's first render compiled for 32 s against 5 s at 3.  Paths beyond
the cached bounce, which Mitsuba's path follows whatever the BSDF, are
tested on glass and mirrors: test_traced_lobes_converge_with_their_samples,
the glass sphere at depth 8, tests/test_gather.py.)  The sphere's pixels
must match `path` in the mean within 3%; a BSDF the cache cannot serve says
so in ``stats['harmonics']['materials']``.  `path`'s images are converged
references in tests/data/bsdf_references.npz (tests/data/make_references.py).

Measured (llvm_ad_rgb, 48^2, 32 spp against 1024-spp `path`, max_depth 6,
the sphere's mean, chain gather on): every BSDF within 1.1% except normalmap
(-1.8%); `path` varies by 0.1% from seed to seed.  The same
scenes before (the diffuse part from ``eval_diffuse_reflectance``,
transmission given direct light only): dielectric -90%, thindielectric
-84%, roughdielectric -79%, roughconductor +108% (+176% anisotropic),
principled +83% (+104% metallic), blendbsdf +70%, mask +45%, roughplastic
+13%, plastic +6%.
"""

import mitsuba as mi
import numpy as np
import pytest

from conftest import DATA, splat_integrator

T = mi.ScalarTransform4f
RES = 48


def rgb(v):
    return {'type': 'rgb', 'value': v}


def _bitmap(kind):
    y, x = np.mgrid[0:64, 0:64] / 64.0
    if kind == 'height':
        return mi.Bitmap(np.ascontiguousarray((0.5 + 0.5 * np.sin(12 * x) * np.sin(12 * y))
                                              [..., None].astype(np.float32)))
    n = np.stack([0.3 * np.sin(10 * x), 0.3 * np.cos(10 * y), np.ones_like(x)], -1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    return mi.Bitmap(np.ascontiguousarray((0.5 * n + 0.5).astype(np.float32)))


BSDFS = {
    'diffuse': lambda: {'type': 'diffuse', 'reflectance': rgb(0.6)},
    'plastic': lambda: {'type': 'plastic', 'diffuse_reflectance': rgb(0.5)},
    'roughplastic': lambda: {'type': 'roughplastic', 'diffuse_reflectance': rgb(0.5),
                             'alpha': 0.2},
    'conductor': lambda: {'type': 'conductor'},
    'roughconductor': lambda: {'type': 'roughconductor', 'alpha': 0.2},
    'roughconductor_anisotropic': lambda: {'type': 'roughconductor', 'alpha_u': 0.05,
                                           'alpha_v': 0.3},
    'dielectric': lambda: {'type': 'dielectric'},
    'thindielectric': lambda: {'type': 'thindielectric'},
    'roughdielectric': lambda: {'type': 'roughdielectric', 'alpha': 0.2},
    'principled': lambda: {'type': 'principled', 'base_color': rgb(0.5), 'roughness': 0.4},
    'principled_metallic': lambda: {'type': 'principled', 'base_color': rgb(0.6),
                                    'metallic': 1.0, 'roughness': 0.3},
    'principledthin': lambda: {'type': 'principledthin', 'base_color': rgb(0.5)},
    'blendbsdf': lambda: {'type': 'blendbsdf', 'weight': 0.5, 'a': {'type': 'diffuse'},
                          'b': {'type': 'roughconductor', 'alpha': 0.3}},
    'twosided': lambda: {'type': 'twosided', 'b': {'type': 'diffuse', 'reflectance': rgb(0.4)}},
    'mask': lambda: {'type': 'mask', 'opacity': 0.5, 'b': {'type': 'diffuse'}},
    'bumpmap': lambda: {'type': 'bumpmap', 'scale': 0.3,
                        'arbitrary': {'type': 'bitmap', 'bitmap': _bitmap('height'), 'raw': True},
                        'bsdf': {'type': 'diffuse'}},
    'normalmap': lambda: {'type': 'normalmap',
                          'normalmap': {'type': 'bitmap', 'bitmap': _bitmap('normal'), 'raw': True},
                          'bsdf': {'type': 'roughplastic'}},
    'pplastic': lambda: {'type': 'pplastic'},
}


def sphere_scene(bsdf):
    return mi.load_dict({
        'type': 'scene',
        'floor': {'type': 'rectangle',
                  'to_world': T().translate([0, -1, 0]).rotate([1, 0, 0], -90).scale(4),
                  'bsdf': {'type': 'diffuse', 'reflectance': rgb(0.5)}},
        'wall': {'type': 'rectangle', 'to_world': T().translate([0, 1, -2]).scale([4, 2, 1]),
                 'bsdf': {'type': 'diffuse', 'reflectance': rgb([0.7, 0.3, 0.2])}},
        'sphere': {'type': 'sphere', 'center': [0.0, -0.2, 0.0], 'radius': 0.8, 'bsdf': bsdf},
        'sky': {'type': 'constant', 'radiance': rgb(1.0)},
        'sun': {'type': 'point', 'position': [2.0, 3.0, 2.0], 'intensity': rgb(8.0)},
        'sensor': {'type': 'perspective', 'fov': 50,
                   'to_world': T().look_at(origin=[0, 0.6, 4.0], target=[0, -0.3, 0],
                                           up=[0, 1, 0]),
                   'film': {'type': 'hdrfilm', 'width': RES, 'height': RES,
                            'rfilter': {'type': 'box'}}}})


def cornell_sphere_scene(bsdf, radius=0.45):
    """A sphere of ``bsdf`` on the floor of ``mi.cornell_box()`` (box filter)."""
    d = mi.cornell_box()
    d['sensor']['film'].update(width=RES, height=RES, rfilter={'type': 'box'})
    d['sphere'] = {'type': 'sphere', 'center': [0, -1 + radius, 0], 'radius': radius,
                   'bsdf': bsdf}
    return mi.load_dict(d)


# Where each BSDF is tried: its scene, `path`'s depth and the reference's
# spp (glass at depth 3 sees the Cornell box's small light through the
# sphere now and then: its reference takes 16x the samples)
PLACES = {'sky': (sphere_scene, 3, 4096), 'cornell': (cornell_sphere_scene, 3, 16384)}
NOISY = {'dielectric': 16, 'thindielectric': 16}
# The glass sphere of issue 29 (radius 0.3 on the Cornell box's floor), at
# the paper's depth and at 8: depth -> (the reference's spp, the splat's).
# The light reaches its 34 pixels through the glass now and then: at 512
# spp the splat's mean varies by 1.3% (depth 3) and 2% (depth 8) from seed
# to seed (8 seeds: 1.006x path's at depth 8); these spp bring it to 1%.
GLASS = {3: (65536, 1024), 8: (65536, 2048)}
# (bump it when a scene above changes: the stored references must be remade)
REFERENCES_VERSION = 2
REFERENCES = DATA / 'bsdf_references.npz'


def reference(place: str, name: str) -> np.ndarray:
    """`path`'s converged image of BSDF ``name`` in ``place``."""
    with np.load(REFERENCES) as f:
        assert int(f['version']) == REFERENCES_VERSION, \
            'tests/data/bsdf_references.npz is of other scenes: python tests/data/make_references.py'
        return f[f'{place}/{name}']


def sphere_pixels(scene):
    sensor = scene.sensors()[0]
    idx = mi.UInt32(np.arange(RES * RES))
    uv = mi.Point2f((mi.Float(idx % RES) + 0.5) / RES, (mi.Float(idx // RES) + 0.5) / RES)
    ray, _ = sensor.sample_ray(0.0, 0.0, uv, mi.Point2f(0.5))
    sphere = [s for s in scene.shapes() if s.id() == 'sphere'][0]
    return np.array(scene.ray_intersect(ray).shape == mi.ShapePtr(sphere)).reshape(RES, RES)


@pytest.mark.slow
@pytest.mark.parametrize('name', list(BSDFS))
def test_bsdf_matches_path(name):
    try:
        scene = sphere_scene(BSDFS[name]())
    except RuntimeError as e:       # a plugin this build of Mitsuba lacks in RGB
        pytest.skip(f'{name} does not load: {str(e).splitlines()[0][:80]}')
    mask = sphere_pixels(scene)
    integ = splat_integrator(accuracy=0.1)
    img = np.array(mi.render(scene, integrator=integ, spp=32, seed=1))
    ref = reference('sky', name)
    assert np.all(np.isfinite(img)) and img.min() >= 0
    assert img[mask].mean() == pytest.approx(ref[mask].mean(), rel=0.03), name
    # and pixel by pixel on the sphere, blurred over 4 x 4 (what a cache can
    # get wrong without the mean showing: a lobe put in the wrong place):
    # within 2x the error of `path` at the same spp
    same = np.array(mi.render(scene, integrator=mi.load_dict({'type': 'path', 'max_depth': 3}),
                              spp=32, seed=3))
    assert _blurred_error(img, ref, mask) <= 2 * _blurred_error(same, ref, mask) + 1e-4, name
    for m in integ.stats['harmonics']['materials']:
        assert m['mode'] in ('cached', 'traced') and (m['mode'] == 'cached' or m['reason'])


@pytest.mark.slow
@pytest.mark.parametrize('name', list(BSDFS))
def test_bsdf_in_the_cornell_box(name):
    """The same BSDF on the floor of the Cornell box (radius 0.45), its
    area light sampled, at max_depth 3: the sphere's mean within 3% of
    `path`'s (a principled metallic sphere was 0.933x, every light sample
    at a fixed offset from its pixel position: engineering notes,
    "Stratified points").  Glass sees the light through itself now and
    then: 16x the samples."""
    try:
        scene = cornell_sphere_scene(BSDFS[name]())
    except RuntimeError as e:
        pytest.skip(f'{name} does not load: {str(e).splitlines()[0][:80]}')
    mask = sphere_pixels(scene)
    img = np.array(mi.render(scene, integrator=splat_integrator(), seed=1,
                             spp=32 * NOISY.get(name, 1)))
    ref = reference('cornell', name)
    assert np.all(np.isfinite(img)) and img.min() >= 0
    assert img[mask].mean() == pytest.approx(ref[mask].mean(), rel=0.03), name


@pytest.mark.slow
@pytest.mark.parametrize('depth', list(GLASS))
def test_glass_sphere_at_the_papers_depth_and_beyond(depth):
    """A glass sphere (radius 0.3) on the Cornell box's floor: its mean
    within 3% of `path`'s at the same max_depth, 3 (what `path` counts
    through it: the light seen through the glass, the room's direct light
    reflected in it) and 8 (the room's light through it, records gathered
    behind it)."""
    scene = cornell_sphere_scene({'type': 'dielectric'}, radius=0.3)
    mask = sphere_pixels(scene)
    img = np.array(mi.render(scene, integrator=splat_integrator(max_depth=depth), seed=1,
                             spp=GLASS[depth][1]))
    ref = reference('glass', str(depth))
    assert img[mask].mean() == pytest.approx(ref[mask].mean(), rel=0.03), depth


def _blurred_error(img, ref, mask, k=4):
    """relMSE of the k x k block means over the blocks mostly on ``mask``."""
    h, w = mask.shape
    blocks = lambda a: a[:h // k * k, :w // k * k].reshape(h // k, k, w // k, k, -1).mean((1, 3))  # noqa: E731
    on = blocks(mask[..., None].astype(float))[..., 0] > 0.75
    b, r = blocks(img), blocks(ref)
    return float(np.mean(((b - r) ** 2 / (r ** 2 + 1e-2))[on]))


def _materials(integ, scene):
    with integ.bound(scene) as ctx:
        return ctx.materials


def test_materials_name_what_is_traced_and_why():
    """Transmission, mask-ignoring BSDFs and delta lobes are traced, each
    with its reason; a rough conductor's diffuse part is zero."""
    from mi_splat import gbuffer
    from mi_splat.gbuffer import SampleGrid
    scene = sphere_scene({'type': 'principled', 'base_color': rgb(0.5)})
    integ = splat_integrator()
    with integ.bound(scene) as ctx:
        (m,) = ctx.materials.summary()
    assert m['mode'] == 'traced' and 'ignores the lobe mask' in m['reason']
    with integ.bound(sphere_scene({'type': 'dielectric'})) as ctx:
        (m,) = ctx.materials.summary()
    assert m['mode'] == 'traced' and 'transmission' in m['reason']
    metal = sphere_scene({'type': 'roughconductor', 'alpha': 0.2})
    sensor = metal.sensors()[0]
    grid = SampleGrid.centres(sensor.film())
    gb = gbuffer.build(metal, sensor, None, grid, centered=True,
                       materials=_materials(integ, metal))
    on_sphere = sphere_pixels(metal).ravel()
    assert np.abs(np.array(gb.rho).T[on_sphere]).max() == 0


def test_traced_lobes_converge_with_their_samples():
    """A glass sphere: with 4 BSDF samples per image sample for its traced
    lobes (the default) its mean stays path's and its error against path
    falls well below that of one sample (trace_samples)."""
    scene = sphere_scene({'type': 'dielectric'})
    mask = sphere_pixels(scene)
    ref = reference('sky', 'dielectric')
    err = {}
    for samples in (1, 4):
        imgs = [np.array(mi.render(scene, integrator=splat_integrator(
            accuracy=0.2, trace_samples=samples), spp=32, seed=seed))
            for seed in (1, 2)]
        assert np.mean(imgs, axis=0)[mask].mean() == pytest.approx(ref[mask].mean(), rel=0.03)
        err[samples] = np.mean([np.mean((i[mask] - ref[mask]) ** 2) for i in imgs])
    assert err[4] < 0.6 * err[1]


def _specular_scene():
    """Glass, a mirror and a sharp rough metal under a sky and a point
    light: no surface has a diffuse lobe or a cached glossy one."""
    return mi.load_dict({
        'type': 'scene',
        'glass': {'type': 'sphere', 'center': [-0.9, 0, 0], 'radius': 0.7,
                  'bsdf': {'type': 'dielectric'}},
        'mirror': {'type': 'sphere', 'center': [0.9, 0, 0], 'radius': 0.7,
                   'bsdf': {'type': 'conductor'}},
        'metal': {'type': 'rectangle', 'to_world': T().translate([0, -0.8, 0])
                  .rotate([1, 0, 0], -90).scale(3),
                  'bsdf': {'type': 'roughconductor', 'alpha': 0.02}},
        'sky': {'type': 'constant', 'radiance': rgb([1.0, 0.8, 0.6])},
        'sun': {'type': 'point', 'position': [2.0, 3.0, 2.0], 'intensity': rgb(8.0)},
        'sensor': {'type': 'perspective', 'fov': 50,
                   'to_world': T().look_at(origin=[0, 0.6, 4.0], target=[0, -0.3, 0],
                                           up=[0, 1, 0]),
                   'film': {'type': 'hdrfilm', 'width': RES, 'height': RES}}})


def test_scene_the_cache_cannot_serve_renders_by_path():
    """Where no surface gets records, every pixel goes through Mitsuba's
    `path` (its cheapest correct estimator): the image is `path`'s own at
    the same seed and spp (to the rounding of the film's atomic sums), and
    ``stats`` says so; asking for
    layers runs the splat's stages, whose image agrees with it in the mean.
    A diffuse floor added to the same scene brings the splat back."""
    scene = _specular_scene()
    integ = splat_integrator()
    img = np.array(mi.render(scene, integrator=integ, spp=8, seed=3))
    path = mi.load_dict({'type': 'path', 'max_depth': 3})
    ref = np.array(mi.render(scene, integrator=path, spp=8, seed=3))
    assert integ.stats['estimator'] == 'path' and integ.stats['records'] == 0
    assert {r['route'] for r in integ.stats['lights']} == {'path'}
    np.testing.assert_allclose(img, ref, rtol=1e-5, atol=1e-6)
    layered = splat_integrator(aovs='direct')
    out = np.array(mi.render(scene, integrator=layered, spp=32, seed=1))[..., :3]
    assert layered.stats['estimator'] == 'splat'
    converged = np.array(mi.render(scene, integrator=path, spp=256, seed=4))
    assert out.mean() == pytest.approx(converged.mean(), rel=0.03)
    diffuse = sphere_scene({'type': 'dielectric'})      # (a diffuse floor and wall)
    mi.render(diffuse, integrator=integ, spp=4)
    assert integ.stats['estimator'] == 'splat' and integ.stats['records'] > 0
