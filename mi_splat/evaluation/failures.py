"""Where caching fails: the cases irradiance caches are known to get wrong,
as scenes built in code, scored as ``check`` scores a scene file.

Each :data:`CASES` entry builds a scene (``res`` pixels wide) and says what
goes wrong for a cache there and what ``radiance_cache_splat`` does about
it.  :func:`run_case` renders it with the splat and with ``path`` at equal
time against a ``path`` reference (cached under the reference cache, keyed
by the case's code) through :func:`mi_splat.check.score_scene`.
``benchmarks/failures.py`` runs them all and writes the table of
``docs/where-caching-fails.md``; ``tests/test_failures.py`` renders each at
a small size.
"""

from __future__ import annotations

import dataclasses
import hashlib
import inspect
import pathlib

import mitsuba as mi
import numpy as np

T = mi.ScalarTransform4f


def _rgb(v):
    return {'type': 'rgb', 'value': v}


def _diffuse(v=0.6):
    return {'type': 'diffuse', 'reflectance': _rgb(v)}


def _camera(origin, target, res, up=(0, 0, 1), fov=45, aspect=1.0, **extra):
    return {'type': 'perspective', 'fov': fov,
            'to_world': T().look_at(origin=origin, target=target, up=up),
            'film': {'type': 'hdrfilm', 'width': res, 'height': max(1, round(res / aspect)),
                     'rfilter': {'type': 'gaussian'}}, **extra}


def _ground(size=10.0, bsdf=None):
    return {'type': 'rectangle', 'to_world': T().scale(size), 'bsdf': bsdf or _diffuse(0.5)}


def _box(center, size, bsdf=None):
    return {'type': 'cube', 'bsdf': bsdf or _diffuse(),
            'to_world': T().translate(list(center)) @ T().scale([s / 2 for s in size])}


def _room(res, light):
    """A closed box room 4 x 4 x 2.5 (walls of two colours), the camera in a
    corner."""
    walls = {
        'floor': {'type': 'rectangle', 'to_world': T().scale(2), 'bsdf': _diffuse(0.6)},
        'ceiling': {'type': 'rectangle', 'bsdf': _diffuse(0.7),
                    'to_world': T().translate([0, 0, 2.5]) @ T().rotate([1, 0, 0], 180)
                    @ T().scale(2)},
        'back': {'type': 'rectangle', 'bsdf': _diffuse([0.6, 0.3, 0.2]),
                 'to_world': T().translate([0, 2, 1.25]) @ T().rotate([1, 0, 0], 90)
                 @ T().scale([2, 1.25, 1])},
        'front': {'type': 'rectangle', 'bsdf': _diffuse(0.6),
                  'to_world': T().translate([0, -2, 1.25]) @ T().rotate([1, 0, 0], -90)
                  @ T().scale([2, 1.25, 1])},
        'left': {'type': 'rectangle', 'bsdf': _diffuse([0.2, 0.4, 0.6]),
                 'to_world': T().translate([-2, 0, 1.25]) @ T().rotate([0, 1, 0], 90)
                 @ T().scale([1.25, 2, 1])},
        'right': {'type': 'rectangle', 'bsdf': _diffuse(0.6),
                  'to_world': T().translate([2, 0, 1.25]) @ T().rotate([0, 1, 0], -90)
                  @ T().scale([1.25, 2, 1])},
    }
    return {'type': 'scene', **walls, **light,
            'sensor': _camera([1.6, -1.6, 2.0], [-0.5, 0.8, 0.4], res, fov=70)}


def windows_sky(width=128):
    """A dim sky with eight bright windows (about 10x its mean radiance, 4% of
    the sphere): museum.exr's case, where no texel passes 20x the mean but
    the windows carry 40% of the power."""
    h = width // 2
    img = np.full((h, width, 3), 0.3, np.float32)
    for k in range(8):
        r0, c0 = 6 + (k % 2) * 14, 4 + k * (width // 8)
        img[r0:r0 + 8, c0:c0 + 5] = 4.5
    return mi.Bitmap(img)


def thin_wall(res):
    """A partition 1 cm thick on a floor, a light on one side only, open
    above: records on the lit side reach across the wall (Eq. 3 passes: same
    normal, a small distance) and leak light onto the dark side."""
    return {'type': 'scene', 'floor': _ground(3.0),
            'wall': _box([0, 0, 0.5], [4, 0.01, 1.0]),
            'lamp': {'type': 'point', 'position': [0, 0.8, 0.5], 'intensity': _rgb(8.0)},
            'sensor': _camera([0, -2.2, 2.6], [0, 0.2, 0], res)}


def grass(res):
    """A field of 120 thin blades under a sun and a sky: geometry finer than
    any record's radius, occlusion that changes from pixel to pixel."""
    rng = np.random.default_rng(4)
    blades = {}
    for i in range(120):
        x, y = rng.uniform(-1.2, 1.2, 2)
        angle, h = rng.uniform(0, 180), rng.uniform(0.25, 0.5)
        blades[f'blade_{i}'] = {
            'type': 'rectangle', 'bsdf': {'type': 'twosided', 'bsdf': _diffuse([0.2, 0.5, 0.1])},
            'to_world': T().translate([x, y, h / 2]) @ T().rotate([0, 0, 1], angle)
            @ T().rotate([1, 0, 0], 90) @ T().scale([0.015, h / 2, 1])}
    return {'type': 'scene', 'ground': _ground(4.0, _diffuse([0.35, 0.3, 0.2])), **blades,
            'sky': {'type': 'constant', 'radiance': _rgb(0.6)},
            'sun': {'type': 'directional', 'direction': [-0.4, 0.5, -0.7],
                    'irradiance': _rgb(3.0)},
            'sensor': _camera([0, -2.4, 1.0], [0, 0, 0.15], res)}


def stairs(res):
    """Eight steps lit by an area light: concave corners at every step,
    where the irradiance changes over less than a record's radius."""
    steps = {f'step_{i}': _box([0, 0.25 * i, 0.1 * (i + 1) / 2], [1.5, 0.25, 0.1 * (i + 1)])
             for i in range(8)}
    return {'type': 'scene', 'ground': _ground(4.0), **steps,
            'light': {'type': 'rectangle', 'emitter': {'type': 'area', 'radiance': _rgb(6.0)},
                      'to_world': T().translate([1.2, 0.6, 2.0]) @ T().rotate([1, 0, 0], 180)
                      @ T().scale(0.4)},
            'sensor': _camera([2.2, -1.2, 1.4], [0, 0.8, 0.3], res)}


def grazing(res):
    """A long floor seen at a grazing angle with a fine checkerboard: many
    pixels per record along the view, and texture detail far below a
    record's footprint (the texture is applied per pixel, not cached)."""
    check = {'type': 'diffuse', 'reflectance': {
        'type': 'checkerboard', 'color0': _rgb(0.2), 'color1': _rgb(0.7),
        'to_uv': mi.ScalarTransform4f().scale([40, 40, 1])}}
    return {'type': 'scene', 'ground': _ground(10.0, check),
            'block': _box([0.5, 3.0, 0.3], [0.6, 0.6, 0.6]),
            'sky': {'type': 'constant', 'radiance': _rgb(0.4)},
            'sun': {'type': 'directional', 'direction': [0.3, 0.6, -0.5],
                    'irradiance': _rgb(2.5)},
            'sensor': _camera([0, -4.0, 0.12], [0, 2.0, 0.05], res)}


def spot(res):
    """A closed room lit by a narrow spot light: a small bright patch that
    lights the whole room by one bounce; records far from it see it with
    few of their rays (the low-frequency blotches of the held-out probe)."""
    return _room(res, {'spot': {'type': 'spot', 'cutoff_angle': 12.0, 'beam_width': 9.0,
                                'intensity': _rgb(60.0),
                                'to_world': T().look_at(origin=[0, 0, 2.4], target=[0.3, 0.5, 0],
                                                        up=[0, 1, 0])}})


def mirror_chain(res):
    """A glass sphere between two facing mirrors (max_depth 8): specular
    chains no record serves; the traced lobes carry them."""
    mirror = {'type': 'conductor'}
    return {'type': 'scene', 'ground': _ground(4.0),
            'mirror_a': {'type': 'rectangle', 'bsdf': mirror,
                         'to_world': T().translate([0, 1.2, 0.8]) @ T().rotate([1, 0, 0], 90)
                         @ T().scale([1.2, 0.8, 1])},
            'mirror_b': {'type': 'rectangle', 'bsdf': mirror,
                         'to_world': T().translate([0, -1.2, 0.8]) @ T().rotate([1, 0, 0], -90)
                         @ T().scale([1.2, 0.8, 1])},
            'glass': {'type': 'sphere', 'center': [0, 0, 0.4], 'radius': 0.35,
                      'bsdf': {'type': 'dielectric'}},
            'light': {'type': 'rectangle', 'emitter': {'type': 'area', 'radiance': _rgb(5.0)},
                      'to_world': T().translate([0.6, 0, 2.2]) @ T().rotate([1, 0, 0], 180)
                      @ T().scale(0.35)},
            'sky': {'type': 'constant', 'radiance': _rgb(0.1)},
            'sensor': _camera([2.2, -0.6, 1.2], [0, 0, 0.5], res)}


def textures(res):
    """High-frequency textures and a bump map: the records carry irradiance,
    the texture multiplies it per pixel; the bump map's normals vary faster
    than Eq. (3)'s normal term follows."""
    fine = {'type': 'checkerboard', 'color0': _rgb(0.15), 'color1': _rgb(0.8),
            'to_uv': mi.ScalarTransform4f().scale([64, 64, 1])}
    u = np.linspace(0, 24 * 2 * np.pi, 256, dtype=np.float32)
    height = (0.5 + 0.25 * (np.sin(u)[None, :] + np.sin(u)[:, None]))[..., None]
    bumps = {'type': 'bumpmap', 'scale': 0.02, 'bsdf': _diffuse(0.6),
             'arbitrary': {'type': 'bitmap', 'raw': True,
                           'bitmap': mi.Bitmap(np.ascontiguousarray(height))}}
    return {'type': 'scene', 'ground': _ground(3.0, {'type': 'diffuse', 'reflectance': fine}),
            'ball': {'type': 'sphere', 'center': [0, 0, 0.5], 'radius': 0.5, 'bsdf': bumps},
            'light': {'type': 'rectangle', 'emitter': {'type': 'area', 'radiance': _rgb(5.0)},
                      'to_world': T().translate([0.8, -0.5, 2.0]) @ T().rotate([1, 0, 0], 180)
                      @ T().scale(0.4)},
            'sky': {'type': 'constant', 'radiance': _rgb(0.15)},
            'sensor': _camera([0, -2.4, 1.4], [0, 0, 0.4], res)}


def open_environment(res):
    """An open scene lit only by an environment map with bright windows
    (the documentation scenes' case): the map is split where the records'
    estimate would be noisy (:func:`mi_splat.lights.split_environment`)."""
    return {'type': 'scene', 'ground': _ground(10.0),
            'post': _box([0, 0, 0.6], [0.5, 0.5, 1.2]),
            'ball': {'type': 'sphere', 'center': [1.0, 0.4, 0.4], 'radius': 0.4,
                     'bsdf': _diffuse(0.7)},
            'sky': {'type': 'envmap', 'bitmap': windows_sky()},
            'sensor': _camera([0.5, -4.0, 2.2], [0.3, 0, 0.4], res)}


def hundred_lights(res):
    """A hundred point lights above a floor with blocks: more delta lights
    than are evaluated one by one (8), so they are sampled."""
    lamps = {f'lamp_{i}_{j}': {'type': 'point', 'intensity': _rgb(0.12),
                               'position': [-1.8 + 0.4 * i, -1.8 + 0.4 * j, 1.2]}
             for i in range(10) for j in range(10)}
    blocks = {f'block_{i}': _box([-1 + i, 0.2 * i, 0.25], [0.4, 0.4, 0.5]) for i in range(3)}
    return {'type': 'scene', 'ground': _ground(3.0), **blocks, **lamps,
            'sensor': _camera([0, -3.2, 2.4], [0, 0, 0], res)}


def crop_window(res):
    """The room under its spot light seen through a crop window of the film
    (the right 60% of a film half again as wide): records placed from the
    cropped samples only."""
    scene = spot(res)
    w = round(res * 1.5)
    scene['sensor']['film'].update({'width': w, 'height': res, 'crop_offset_x': w - res,
                                    'crop_offset_y': 0, 'crop_width': res, 'crop_height': res})
    return scene


def thin_lens(res):
    """Out-of-focus edges under a thin-lens camera with a wide aperture: the
    shadow edges and silhouettes of the background are blurred by the lens
    (where the held-out probe saw speckles)."""
    scene = thin_wall(res)
    scene['post'] = _box([0.6, -0.8, 0.3], [0.2, 0.2, 0.6])
    scene['sensor'] = {**_camera([0, -2.2, 2.6], [0, 0.2, 0], res), 'type': 'thinlens',
                       'aperture_radius': 0.08, 'focus_distance': 2.2}
    return scene


@dataclasses.dataclass
class Case:
    name: str
    build: object           # res -> scene dict
    fails: str              # what goes wrong for a cache there
    max_depth: int = 3


CASES = {c.name: c for c in (
    Case('thin_wall', thin_wall, 'light leaks through thin walls and gaps'),
    Case('grass', grass, 'thin features'),
    Case('stairs', stairs, 'concave corners at every step'),
    Case('grazing', grazing, 'grazing views, fine texture'),
    Case('spot', spot, 'a small spot light lighting a room by one bounce'),
    Case('mirror_chain', mirror_chain, 'glass and mirror chains', max_depth=8),
    Case('textures', textures, 'high-frequency textures and bump maps'),
    Case('open_environment', open_environment, 'an open scene lit only by an environment'),
    Case('hundred_lights', hundred_lights, 'a hundred lights'),
    Case('crop_window', crop_window, 'a crop window'),
    Case('thin_lens', thin_lens, 'out-of-focus edges (thin lens)'),
)}


def _key(case: Case, res: int, ref_spp: int) -> str:
    src = inspect.getsource(inspect.getmodule(case.build))
    return hashlib.sha1(f'{case.name} {res} {ref_spp} {case.max_depth} {mi.__version__} '
                        f'{mi.variant()}\n{src}'.encode()).hexdigest()[:16]


def run_case(case: Case, res: int = 128, spp: int = 8, ref_spp: int = 1024, out_dir=None,
             cache_dir=None, denoised: bool = True):
    """``case`` through :func:`mi_splat.check.score_scene`: a Row."""
    from .. import check
    from ..reference import DEFAULT_DIR, Reference, cached_halves, render_path

    scene = mi.load_dict(case.build(res))
    row = check.Row(scene=case.name, status='failed', max_depth=case.max_depth)
    cache = pathlib.Path(cache_dir or DEFAULT_DIR) / 'failures'

    def reference():
        files = [cache / f'{case.name}_{res}_{_key(case, res, ref_spp)}_{h}.exr' for h in 'ab']
        halves = cached_halves(files, lambda i: render_path(
            scene, max(1, ref_spp // 2), case.max_depth, seed=21 + i)[..., :3])
        halves = [h[..., :3] for h in halves]
        return Reference(halves[0], halves[1], ref_spp)
    row = check.score_scene(scene, row, spp, reference, out_dir, denoised=denoised)
    # (the scene goes with this frame: a scene left alive keeps its plugins
    # registered, and Dr.Jit's calls through a BSDF pointer dispatch over all)
    return row
