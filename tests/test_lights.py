"""Light routing (mi_splat.lights): every emitter through one estimator, no
light counted twice or dropped, each route against a known answer or `path`."""

import mitsuba as mi
import numpy as np
import pytest

from conftest import SCENES, RayCounter, splat_integrator
from test_analytic import LE, RHO, closed_sphere

from mi_splat import lights
from mi_splat.evaluation.failures import windows_sky

T = mi.ScalarTransform4f


def camera(origin, target, res, fov=40, up=(0, 1, 0), rfilter='box'):
    return {'type': 'perspective', 'fov': fov,
            'to_world': T().look_at(origin=origin, target=target, up=up),
            'film': {'type': 'hdrfilm', 'width': res, 'height': res,
                     'rfilter': {'type': rfilter}}}


def diffuse(value=RHO):
    return {'type': 'diffuse', 'reflectance': {'type': 'rgb', 'value': value}}


def blurred(img, k):
    h, w = img.shape[0] // k * k, img.shape[1] // k * k
    return img[:h, :w].reshape(h // k, k, w // k, k, -1).mean(axis=(1, 3))


def routes(integ):
    return {r['type']: r['route'] for r in integ.stats['lights']}


def path_image(scene, spp, max_depth=3, seed=5):
    return np.array(mi.render(scene, integrator=mi.load_dict(
        {'type': 'path', 'max_depth': max_depth}), spp=spp, seed=seed))


# ----------------------------------------------------------------------------
#                          Environment through the cache
# ----------------------------------------------------------------------------

def plane_under_sky(res=16):
    return mi.load_dict({
        'type': 'scene',
        'sky': {'type': 'constant', 'radiance': {'type': 'rgb', 'value': 1.0}},
        'plane': {'type': 'rectangle', 'to_world': T().scale(1000), 'bsdf': diffuse()},
        'sensor': camera([0, 0, 2], [0, 0, 0], res)})


def test_plane_under_uniform_sky_through_the_cache():
    """Every hemisphere ray of a record on an open plane escapes to a sky of
    radiance 1: its irradiance is exactly pi, and the plane reflects exactly
    rho, with no noise at all (the direct-light stage leaves the sky to the
    records, so it is counted once)."""
    integ = splat_integrator(hemisphere_samples=128)
    img = np.array(mi.render(plane_under_sky(), integrator=integ, spp=4))
    E = integ.cache.to_numpy()['E']
    assert len(E) > 0
    assert np.allclose(E, np.pi, rtol=1e-5)
    assert np.allclose(img, RHO, rtol=1e-4)
    assert routes(integ) == {'ConstantBackgroundEmitter': 'cached'}


@pytest.mark.parametrize('mode', ['exact', 'sample'])
def test_plane_under_uniform_sky_sampled(mode):
    """With the sky sampled per pixel instead, the records are black (an
    escaping ray brings nothing: direct light has the sky) and the image
    is rho on average."""
    integ = splat_integrator(emitter_samples=32, hemisphere_samples=128, direct_light=mode)
    img = np.array(mi.render(plane_under_sky(), integrator=integ, spp=32))
    assert np.all(integ.cache.to_numpy()['E'] == 0) and len(integ.cache) > 0
    assert abs(img.mean() - RHO) < 0.01 * RHO
    assert routes(integ) == {'ConstantBackgroundEmitter': 'sampled'}


def sky_bitmap(width=64):
    """A smooth lat-long sky (y-up, as Mitsuba's envmap): bright and bluish at
    the zenith, dim at the horizon and below, brighter towards +x."""
    h = width // 2
    theta = (np.arange(h) + 0.5) / h * np.pi
    phi = (np.arange(width) + 0.5) / width * 2 * np.pi
    up = np.maximum(np.cos(theta), 0.0)[:, None]
    side = 1.0 + 0.5 * np.cos(phi)[None, :]
    base = 0.2 + 3.0 * up ** 2 * side
    img = np.stack([base, base * 1.1, base * 1.4], axis=-1).astype(np.float32)
    return mi.Bitmap(img)


def rect(center, normal, half, up=(0, 0, 1)):
    c = np.array(center, float)
    return {'type': 'rectangle', 'bsdf': diffuse(0.6),
            'to_world': T().look_at(origin=c, target=c + np.array(normal, float), up=up)
            @ T().scale([half[0], half[1], 1.0])}


def room_with_hole(res):
    """A closed 2 x 2 x 2 room whose ceiling has a 0.8 x 0.8 hole, under a
    smooth environment map: all light enters through the hole."""
    shapes = {
        'floor': rect([0, -1, 0], [0, 1, 0], [1, 1]),
        'left': rect([-1, 0, 0], [1, 0, 0], [1, 1], up=(0, 1, 0)),
        'right': rect([1, 0, 0], [-1, 0, 0], [1, 1], up=(0, 1, 0)),
        'back': rect([0, 0, -1], [0, 0, 1], [1, 1], up=(0, 1, 0)),
        'front': rect([0, 0, 1], [0, 0, -1], [1, 1], up=(0, 1, 0)),
        # ceiling: four strips around the hole |x|, |z| < 0.4
        'c1': rect([0, 1, -0.7], [0, -1, 0], [1, 0.3]),
        'c2': rect([0, 1, 0.7], [0, -1, 0], [1, 0.3]),
        'c3': rect([-0.7, 1, 0], [0, -1, 0], [0.3, 0.4]),
        'c4': rect([0.7, 1, 0], [0, -1, 0], [0.3, 0.4]),
    }
    # (optimize=False: Mitsuba 3.9.1's load_dict merges shapes of equal BSDFs
    # into one with an invalid bounding box, and `path`'s shadow rays towards
    # infinite emitters then stop short; test_merged_scene_shadows)
    return mi.load_dict({'type': 'scene', **shapes,
                         'sky': {'type': 'envmap', 'bitmap': sky_bitmap()},
                         'sensor': camera([0.0, 0.5, 0.95], [0.0, -1.0, -0.2], res, fov=70)},
                        optimize=False)


@pytest.mark.slow
def test_room_lit_through_a_hole_by_an_environment_map():
    """The sky enters a closed room only through a hole in its ceiling: the
    records gather it (sunlit patch, walls, corners) and the render matches
    `path` at the same depth, in the mean and after an 8 x 8 blur."""
    scene = room_with_hole(64)
    integ = splat_integrator(accuracy=0.15, hemisphere_samples=1024)
    img = np.array(mi.render(scene, integrator=integ, spp=4))
    assert routes(integ) == {'EnvironmentMapEmitter': 'cached'}
    assert integ.cache.to_numpy()['E'].max() > 0
    ref = path_image(scene, 2048)
    assert abs(img.mean() - ref.mean()) < 0.02 * ref.mean()
    b, r = blurred(img, 8), blurred(ref, 8)
    assert np.abs(b - r).max() < 0.08 * r.max()
    assert np.sqrt(np.mean((b - r) ** 2)) < 0.06 * r.mean()


@pytest.mark.slow
def test_sun_and_sky_sponza_matches_path():
    """scenes/sponza_sun_sky.xml: the sun exact, the sky through the cache;
    against `path` at the same depth (mean, and 8 x 8 blurred pixels: 2.6%
    rms measured, most of it the anti-aliasing of the sun's shadow edges at
    16 samples per pixel; `path` at 1024 against 4096 spp: 1.0%)."""
    scene = mi.load_file(str(SCENES / 'sponza_sun_sky.xml'), res=64)
    integ = scene.integrator()
    img = np.array(mi.render(scene, spp=16))
    assert routes(integ) == {'DirectionalEmitter': 'exact', 'ConstantBackgroundEmitter': 'cached'}
    ref = path_image(scene, 1024)
    assert abs(img.mean() - ref.mean()) < 0.02 * ref.mean()
    b, r = blurred(img, 8), blurred(ref, 8)
    assert np.sqrt(np.mean((b - r) ** 2)) < 0.04 * r.mean()


def test_transmissive_surface_keeps_the_cached_environment():
    """A clear `thindielectric` pane under a uniform sky, seen from below:
    no record serves its lobes, so the direct-light stage estimates the
    cached sky for them (here the sky seen through the pane and reflected by
    it), and the image matches `path`."""
    scene = mi.load_dict({
        'type': 'scene',
        'sky': {'type': 'constant', 'radiance': {'type': 'rgb', 'value': 1.0}},
        'pane': {'type': 'rectangle', 'to_world': T().scale(10),
                 'bsdf': {'type': 'thindielectric'}},
        'ground': {'type': 'rectangle', 'bsdf': diffuse(),
                   'to_world': T().translate([0, 0, -3]) @ T().scale(100)},
        'sensor': camera([0, 0, -1], [0, 0.2, 1], 16)})
    integ = splat_integrator(hemisphere_samples=128)
    img = np.array(mi.render(scene, integrator=integ, spp=16))
    ref = path_image(scene, 256)
    assert abs(img.mean() - ref.mean()) < 0.02 * ref.mean()


def test_area_lights_through_the_cache_are_counted_once():
    """direct_light='cache' sends the emitting sphere's light through the
    records: its walls' emission is what the records' rays see, and the
    direct-light stage skips it, so each pixel is still Le (1 + rho + rho^2)
    and records hold E = pi Le (1 + rho)."""
    integ = splat_integrator(direct_light='cache', hemisphere_samples=512)
    img = np.array(mi.render(closed_sphere(), integrator=integ, spp=4))
    assert routes(integ) == {'AreaLight': 'cached'}
    expected = LE * (1 + RHO + RHO ** 2)
    assert abs(img.mean() - expected) < 0.01 * expected
    E = integ.cache.to_numpy()['E']
    assert abs(E.mean() - np.pi * LE * (1 + RHO)) < 0.02 * np.pi * LE * (1 + RHO)


# ----------------------------------------------------------------------------
#                                Delta lights
# ----------------------------------------------------------------------------

def lamp_scene(n_lights=2, res=24):
    scene = {'type': 'scene', 'floor': {'type': 'rectangle', 'to_world': T().scale(5),
                                        'bsdf': diffuse()},
             'sensor': camera([0, -3, 4], [0, 0, 0], res, fov=45)}
    for i in range(n_lights):
        a = 2 * np.pi * i / n_lights
        scene[f'lamp{i}'] = {'type': 'point', 'position': [1.5 * np.cos(a), 1.5 * np.sin(a), 1.0],
                             'intensity': {'type': 'rgb', 'value': [4.0, 3.0 + i % 2, 2.0]}}
    scene['spot'] = {'type': 'spot', 'cutoff_angle': 40,
                     'to_world': T().look_at(origin=[0, 0, 2.5], target=[0.5, 0, 0], up=[0, 1, 0]),
                     'intensity': {'type': 'rgb', 'value': 6.0}}
    return mi.load_dict(scene)


def edge_scene(rfilter='box', res=48):
    """A floor under a spot light's sharp cone and a point light that a post
    shadows: the direct light's contrast is at edges."""
    d = {'type': 'scene', 'floor': {'type': 'rectangle', 'to_world': T().scale(5),
                                    'bsdf': diffuse()},
         'post': {'type': 'cube', 'bsdf': diffuse(),
                  'to_world': T().translate([0.5, 0.3, 0.3]) @ T().scale(0.3)},
         'spot': {'type': 'spot', 'cutoff_angle': 25, 'beam_width': 24.5,
                  'to_world': T().look_at(origin=[0, 0, 3], target=[0, 0, 0], up=[0, 1, 0]),
                  'intensity': {'type': 'rgb', 'value': 20.0}},
         'lamp': {'type': 'point', 'position': [-1.5, 1.0, 2.0],
                  'intensity': {'type': 'rgb', 'value': 6.0}},
         'sensor': camera([0, -3, 4], [0, 0, 0], res, fov=45)}
    d['sensor']['film']['rfilter'] = {'type': rfilter}
    return mi.load_dict(d, optimize=False)


def test_delta_lights_are_exact():
    """Point and spot lights are evaluated once per sample with one shadow
    ray: the direct light has no light-selection noise (two seeds agree
    where `emitter_samples=1` sampling would differ by a lot) and equals
    Mitsuba's `direct` converged."""
    scene = lamp_scene()
    a, b = [np.array(mi.render(scene, integrator=splat_integrator(max_depth=2), spp=16, seed=s))
            for s in (1, 2)]
    # (Mitsuba's `direct` with emitter_samples = N > 1 multiplies delta lights
    # by N in 3.9.1: the reference keeps its default of one)
    ref = np.array(mi.render(scene, integrator=mi.load_dict({'type': 'direct'}), spp=16384))
    lit = ref.mean(-1) > 0.05
    assert np.abs(a - b)[lit].mean() < 0.01 * ref[lit].mean()
    assert np.abs(a - ref)[lit].mean() < 0.015 * ref[lit].mean()
    # one light sample per pixel: a sampled light is chosen among the three,
    # the exact ones are all evaluated (no selection noise between seeds)
    one = dict(max_depth=2, direct_supersampling=1, direct_refine=0, direct_filter=0)
    exact, sampled = [[np.array(mi.render(scene, integrator=splat_integrator(
        **one, direct_light=mode), spp=1, seed=s)) for s in (1, 2)] for mode in ('auto', 'sample')]
    assert np.abs(sampled[0] - sampled[1])[lit].mean() > \
        5 * np.abs(exact[0] - exact[1])[lit].mean()
    integ = splat_integrator(max_depth=2, direct_supersampling=4, direct_refine=0)
    with RayCounter() as cast:
        mi.render(scene, integrator=integ, spp=1)
    assert set(routes(integ).values()) == {'exact'}
    # the rays the render cast, counted at the scene's ray calls: per image
    # sample its G-buffer ray and 4 x (a camera ray and a shadow ray for
    # each of the three lights), no BSDF sample
    assert integ.stats['rays'] == cast.rays == 24 * 24 * (1 + 4 * (1 + 3))


def test_many_delta_lights_are_sampled():
    """Above MAX_EXACT delta lights they are sampled, not evaluated one by
    one, and the image is still right on average."""
    scene = lamp_scene(lights.MAX_EXACT)
    integ = splat_integrator(max_depth=2, emitter_samples=4)
    img = np.array(mi.render(scene, integrator=integ, spp=64))
    assert set(routes(integ).values()) == {'sampled'}
    ref = np.array(mi.render(scene, integrator=mi.load_dict({'type': 'direct'}), spp=4096))
    assert abs(img.mean() - ref.mean()) < 0.02 * ref.mean()
    # every lamp's pool of light where it should be: the image's 4 x 4 blocks
    # (each 6 x 6 pixels) within 2% of the reference's (measured: 0.5%; one
    # lamp 15% too bright moves a block by 5% and the mean by only 1.6%)
    blocks = lambda a: a.reshape(4, 6, 4, 6, 3).mean(axis=(1, 3))   # noqa: E731
    b, r = blocks(img), blocks(ref)
    lit = r > 0.05 * r.max()
    assert np.all(np.abs(b - r)[lit] <= 0.02 * r[lit]), (b / np.maximum(r, 1e-9))


# ----------------------------------------------------------------------------
#                         Area lights: stratified MIS
# ----------------------------------------------------------------------------

def soft_shadow_scene(res=32, rfilter='box'):
    """A floor under a square area light, partly shadowed by a smaller square:
    a penumbra seen from a camera that sees nothing but the floor (no
    geometric edge, so the pixels' error is the light samples')."""
    return mi.load_dict({
        'type': 'scene',
        'floor': {'type': 'rectangle', 'to_world': T().scale(3), 'bsdf': diffuse()},
        'blocker': {'type': 'rectangle', 'bsdf': diffuse(),
                    'to_world': T().translate([0.25, 0, 1.2]) @ T().scale(0.3)},
        'light': {'type': 'rectangle', 'flip_normals': True,
                  'to_world': T().translate([0, 0, 2]) @ T().scale(0.5),
                  'emitter': {'type': 'area', 'radiance': {'type': 'rgb', 'value': 5.0}}},
        'sensor': camera([0, 0, 0.8], [0, 0, 0], res, fov=60, rfilter=rfilter)},
        optimize=False)


def test_area_light_samples_are_stratified_across_a_pixel():
    """A soft shadow under an area light, direct light only: the error of the
    stratified light samples falls faster than 1/N and is several times
    lower than independent sampling (Mitsuba's `direct`) at 64 samples per
    pixel (the rate of the pattern itself: no adaptive refinement)."""
    scene = soft_shadow_scene()
    ref = np.array(mi.render(scene, integrator=mi.load_dict(
        {'type': 'direct', 'emitter_samples': 16, 'bsdf_samples': 16}), spp=4096, seed=9))
    ours = {spp: np.array(mi.render(scene, integrator=splat_integrator(
        max_depth=2, direct_refine=0, direct_supersampling=4, direct_filter=0), spp=spp,
        seed=3))
        for spp in (4, 64)}
    mse = {spp: np.mean((img - ref) ** 2) for spp, img in ours.items()}
    theirs = np.array(mi.render(scene, integrator=mi.load_dict({'type': 'direct'}), spp=64,
                                seed=3))
    assert mse[4] / mse[64] > 16 * 1.5
    assert np.mean((theirs - ref) ** 2) > 3 * mse[64]


def floor_under_square_light(height, half_size, eye, floor=1000):
    return mi.load_dict({
        'type': 'scene',
        'floor': {'type': 'rectangle', 'to_world': T().scale(floor), 'bsdf': diffuse()},
        'light': {'type': 'rectangle',
                  'to_world': T().translate([0, 0, height]).rotate([1, 0, 0], 180)
                  .scale(half_size),
                  'emitter': {'type': 'area', 'radiance': {'type': 'rgb', 'value': 5.0}}},
        'sensor': camera(eye, [0, 0, 0], 24)})


@pytest.mark.parametrize('near', [False, True])
def test_bsdf_samples_only_where_they_find_the_light(near):
    """A diffuse floor under a square area light, direct light only.  Far
    from a small light (3 above, 0.1 wide) a diffuse surface's BSDF sample
    rarely hits it: every direct-light ray is estimated by its light
    samples alone (stats['direct_light_only']).  Close under a wide light
    (0.2 above, 1 wide, over a floor 3 wide) light samples of the nearby
    edges are noisy and BSDF samples with MIS are kept on every ray.  Either way the image
    agrees with path tracing."""
    scene = floor_under_square_light(*((0.2, 0.5, [0, -3, 1], 1.5) if near else
                                       (3.0, 0.05, [0, 0, 2])))
    integ = splat_integrator(max_depth=2)
    ours = np.array(mi.render(scene, integrator=integ, spp=4, seed=1))
    st = integ.stats
    rays = st['direct_supersampling'] * (st['samples'] + st['direct_refined'] * 4 * 3)
    assert st['direct_light_only'] == (0 if near else rays)
    ref = path_image(scene, 1024, max_depth=2)
    assert abs(ours.mean() / ref.mean() - 1) < 0.02


def test_routes_follow_max_depth():
    """Without the cache (max_depth 2) the environment is sampled."""
    integ = splat_integrator(max_depth=2)
    mi.render(plane_under_sky(8), integrator=integ, spp=1)
    assert routes(integ) == {'ConstantBackgroundEmitter': 'sampled'}


def test_merged_scene_shadows():
    """Mitsuba 3.9.1's `load_dict` merges shapes of equal BSDFs into one
    whose bounding box is invalid, and a shadow ray to a directional light's
    sample point (on the scene's bounding sphere) then stops short of
    occluders.  Shadow rays towards infinite emitters run without end here,
    so the merged scene renders as the unmerged one does with `path`."""
    bsdf = diffuse()
    d = {'type': 'scene',
         'ground': {'type': 'rectangle', 'to_world': T().scale(5), 'bsdf': bsdf},
         'roof': {'type': 'rectangle', 'to_world': T().translate([0, 0, 1]), 'bsdf': bsdf},
         'sun': {'type': 'directional', 'direction': [0.3, 0, -1],
                 'irradiance': {'type': 'rgb', 'value': 3.0}},
         'sensor': camera([0, -4, 0.6], [0, 0, 0], 24, up=(0, 0, 1))}
    merged = mi.load_dict(d)
    assert not merged.bbox().valid()        # the Mitsuba behaviour this guards against
    ours = np.array(mi.render(merged, integrator=splat_integrator(max_depth=2), spp=16))
    ref = path_image(mi.load_dict(d, optimize=False), 256, max_depth=2)
    assert abs(ours.mean() - ref.mean()) < 0.01 * ref.mean()
    assert np.abs(blurred(ours, 4) - blurred(ref, 4)).max() < 0.05 * ref.max()


def sky_with_sun(width=128):
    """The smooth sky of sky_bitmap() plus a small disc 2000 times brighter
    (a sun baked into the map, at 60 degrees from the zenith)."""
    img = np.array(sky_bitmap(width))
    h = width // 2
    theta = ((np.arange(h) + 0.5) / h * np.pi)[:, None]
    phi = ((np.arange(width) + 0.5) / width * 2 * np.pi)[None, :]
    d = np.stack(np.broadcast_arrays(np.sin(theta) * np.cos(phi), np.cos(theta),
                                     np.sin(theta) * np.sin(phi)), -1)
    sun = np.array([np.sin(np.pi / 3), np.cos(np.pi / 3), 0.0])
    img[d @ sun > np.cos(np.radians(3))] = 2000.0
    return mi.Bitmap(img.astype(np.float32))


@pytest.mark.parametrize('sky', ['envmap', 'sunsky'])
def test_environment_with_a_sun_is_split(sky):
    """An environment with a small bright peak (an envmap with a sun baked
    in, or Mitsuba's `sunsky`) is split: the smooth part through the cache,
    the peak (the sun) sampled per pixel.  The two parts sum to the
    original, and a plane with a post casting a sun shadow matches `path`."""
    emitter = {'type': 'envmap', 'bitmap': sky_with_sun()} if sky == 'envmap' else \
        {'type': 'sunsky', 'sun_direction': [0.4, 0.3, 0.8]}
    scene = mi.load_dict({
        'type': 'scene', 'sky': emitter,
        'ground': {'type': 'rectangle', 'to_world': T().scale(20), 'bsdf': diffuse()},
        'post': {'type': 'cube', 'bsdf': diffuse(),
                 'to_world': T().translate([0, 0, 1]) @ T().scale([0.2, 0.2, 1])},
        'sensor': camera([0, -6, 3], [0, 0, 0.5], 32, up=(0, 0, 1))}, optimize=False)
    routing = lights.LightRouting(scene)
    assert [r.route for r in routing.routes] == ['cached', 'sampled']
    smooth, peaked = routing.cached.environment, routing.sampled.environment
    rng = np.random.default_rng(3)
    d = mi.warp.square_to_uniform_sphere(mi.Point2f(rng.random((2, 4096)).astype(np.float32)))
    si = mi.SurfaceInteraction3f()
    si.wi = -d
    env = scene.environment()
    assert np.allclose(np.array(smooth.eval(si) + peaked.eval(si)), np.array(env.eval(si)),
                       rtol=1e-4, atol=1e-5)
    img = np.array(mi.render(scene, integrator=splat_integrator(hemisphere_samples=256),
                             spp=16))
    ref = path_image(scene, 1024)
    assert abs(img.mean() - ref.mean()) < 0.02 * ref.mean()
    assert np.abs(blurred(img, 4) - blurred(ref, 4)).mean() < 0.03 * ref.mean()


@pytest.mark.parametrize('rfilter', ['box', 'gaussian'])
def test_direct_supersampling_antialiases_shadow_edges(rfilter):
    """The direct light on four stratified camera rays per sample: the same
    image on average, and its error at the sharp edges of a spot light's cone
    and of point-light shadows falls well below one ray per sample's, with a
    box and with a Gaussian filter (each ray developed at its own position)."""
    scene = edge_scene(rfilter)
    ref = np.array(mi.render(scene, integrator=mi.load_dict({'type': 'direct'}), spp=8192))
    err = {}
    for D in (1, 4):
        img = np.array(mi.render(scene, integrator=splat_integrator(
            max_depth=2, direct_supersampling=D, direct_refine=0), spp=4, seed=2))
        assert abs(img.mean() - ref.mean()) < 0.01 * ref.mean()
        err[D] = np.mean((img - ref) ** 2)
    assert err[4] < 0.4 * err[1]


@pytest.mark.parametrize('rfilter', ['box', 'gaussian'])
def test_refining_every_pixel_equals_supersampling(rfilter):
    """``direct_refine`` continues each refined pixel's stratified sequence:
    with every pixel refined (an unoccluded area light's samples disagree in
    every pixel of a floor that fills the view; a bound below any noise), one ray per sample and three more per
    ray cast the very rays, and light samples, of four rays per sample: the
    same image to rounding, with a box filter and with a Gaussian (whose
    rays then all weigh alike)."""
    d = {'type': 'scene', 'floor': {'type': 'rectangle', 'to_world': T().scale(20),
                                    'bsdf': diffuse()},
         'light': {'type': 'rectangle', 'emitter': {'type': 'area', 'radiance': {
             'type': 'rgb', 'value': 8.0}}, 'to_world': T().look_at(
                 origin=[0.5, 0.5, 2], target=[0.5, 0.5, 0], up=[0, 1, 0]) @ T().scale(0.25)},
         'sensor': camera([0, -3, 4], [0, 0, 0], 24, fov=45)}
    d['sensor']['film']['rfilter'] = {'type': rfilter}
    scene = mi.load_dict(d, optimize=False)
    ss = np.array(mi.render(scene, integrator=splat_integrator(
        max_depth=2, direct_supersampling=4, direct_refine=0), spp=4, seed=3))
    integ = splat_integrator(max_depth=2, direct_supersampling=1, direct_refine=1e-30)
    refined = np.array(mi.render(scene, integrator=integ, spp=4, seed=3))
    assert integ.stats['direct_refined'] > 0.98 * 24 * 24
    assert np.abs(refined - ss).max() < 1e-5 * ss.max()


@pytest.mark.parametrize('rfilter', ['box', 'gaussian'])
def test_refinement_goes_to_the_edges(rfilter):
    """Adaptive anti-aliasing of the direct light: the pixels across the
    cone's edge and the shadows get four times their rays, which removes most
    of the edges' error for a small share of the rays (against 4x the rays
    everywhere), leaves the mean unbiased (with a Gaussian, refined pixels'
    rays weigh 1/4 in the filter's mean), and counts its rays."""
    scene = edge_scene(rfilter)
    ref = np.array(mi.render(scene, integrator=mi.load_dict({'type': 'direct'}), spp=8192))
    err, rays = {}, {}
    refined = 0
    for name, D, bound in (('plain', 2, 0.0), ('refined', 2, 1e-3), ('all', 8, 0.0)):
        integ = splat_integrator(max_depth=2, direct_supersampling=D, direct_refine=bound)
        with RayCounter() as cast:
            img = np.array(mi.render(scene, integrator=integ, spp=4, seed=2))
        assert abs(img.mean() - ref.mean()) < 0.01 * ref.mean()
        err[name] = np.mean((img - ref) ** 2)
        rays[name] = cast.rays              # (counted at the scene's ray calls)
        assert integ.stats['rays'] == cast.rays
        refined = max(refined, integ.stats['direct_refined'])
    assert 0.02 * 48 * 48 < refined < 0.3 * 48 * 48
    # a refined pixel casts what four times the direct rays cast there
    # (the render with D = 8 everywhere tells what that is per pixel)
    per_pixel = (rays['all'] - rays['plain']) / (48 * 48)
    assert rays['refined'] - rays['plain'] == refined * per_pixel
    # (with a Gaussian the edges' error spreads to neighbours left unrefined)
    assert err['refined'] < 0.55 * err['plain']
    assert err['refined'] < (1.2 if rfilter == 'box' else 2.5) * err['all']
    assert rays['refined'] - rays['plain'] < 0.3 * (rays['all'] - rays['plain'])


def test_refinement_leaves_smooth_light_alone():
    """A floor under a point light, no edge in view: no pixel's rays disagree
    enough to be refined, and the image is the unrefined one."""
    scene = mi.load_dict({
        'type': 'scene', 'floor': {'type': 'rectangle', 'to_world': T().scale(2), 'bsdf': diffuse()},
        'lamp': {'type': 'point', 'position': [0.3, 0.2, 1.5], 'intensity': {'type': 'rgb', 'value': 3.0}},
        'sensor': camera([0, 0, 3], [0, 0, 0], 32, fov=30)})
    imgs = []
    for bound in (0.0, 1e-3):
        integ = splat_integrator(max_depth=2, direct_refine=bound)
        imgs.append(np.array(mi.render(scene, integrator=integ, spp=4, seed=1)))
        assert integ.stats['direct_refined'] == 0
    assert np.array_equal(imgs[0], imgs[1])


def test_record_variance_of_an_environment():
    """record_relvar: zero for a constant map, unchanged by a scale, and the
    windows' map is split at a ratio that brings it within the bound for the
    records' rays (fewer rays: a lower ratio, more of the power sampled),
    while a smooth sky, bright above and dim below, stays whole."""
    flat = np.ones((32, 64))
    assert abs(lights.record_relvar(flat)) < 1e-9
    win = np.array(windows_sky()) @ lights._LUMINANCE
    assert lights.record_relvar(3 * win) == pytest.approx(lights.record_relvar(win), rel=1e-9)
    scene = lambda bitmap: mi.load_dict({'type': 'scene', 'e': {'type': 'envmap',  # noqa: E731
                                                               'bitmap': bitmap}})
    assert lights.split_environment(scene(sky_bitmap()), scene(sky_bitmap()).environment()) \
        is None
    s = scene(windows_sky())
    shares = []
    for rays in (512, 64):
        smooth, peaked, share, what = lights.split_environment(s, s.environment(), rays)
        rest = np.array(mi.traverse(smooth)['data'])[:, 1:-1, :3] @ lights._LUMINANCE
        assert lights.record_relvar(rest) <= lights.RECORD_RELVAR * rays
        shares.append(share)
    assert 0.3 < shares[0] <= shares[1]


def test_environment_windows_make_no_blotches():
    """Under the windows' sky a ground plane with a post: the windows are
    split off and sampled per pixel, and the image's error blurred over 8 x 8
    pixels is at most twice `path`'s at the same spp (with the windows in the
    records it was several times `path`'s: low-frequency blotches)."""
    scene = mi.load_dict({
        'type': 'scene', 'sky': {'type': 'envmap', 'bitmap': windows_sky()},
        'ground': {'type': 'rectangle', 'to_world': T().scale(20), 'bsdf': diffuse()},
        'post': {'type': 'cube', 'bsdf': diffuse(),
                 'to_world': T().translate([0, 0, 1]) @ T().scale([0.3, 0.3, 1])},
        'sensor': camera([0, -6, 3], [0, 0, 0.5], 64, up=(0, 0, 1))}, optimize=False)
    integ = splat_integrator(hemisphere_samples=256)
    img = np.array(mi.render(scene, integrator=integ, spp=16))
    assert [r['route'] for r in integ.stats['lights']] == ['cached', 'sampled']
    ref = path_image(scene, 2048)
    pth = path_image(scene, 16, seed=9)
    err = lambda a: np.mean((blurred(a, 8) - blurred(ref, 8)) ** 2)  # noqa: E731
    assert abs(img.mean() - ref.mean()) < 0.02 * ref.mean()
    assert err(img) < 2 * err(pth)
