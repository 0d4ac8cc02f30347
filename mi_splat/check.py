"""``python -m mi_splat check SCENE.xml|DIR [-a SEARCH_DIR]...``: a user's
own scenes through ``radiance_cache_splat`` and ``path`` at equal time.

Per scene file: load it as Mitsuba does (the file resolver searches the
scene's folder, then each ``-a`` folder, as Mitsuba's own command line),
scale its film so that its longer side is ``res`` pixels, and render

* ``radiance_cache_splat`` at ``spp`` (its first render compiles; the
  timed one is the second), with the scene integrator's ``max_depth``
  (2 for ``direct``; 3 where it has none),
* ``path`` at the same ``max_depth`` given the same time (its spp from a
  warm timed render),
* ``path`` + OIDN (:mod:`mi_splat.evaluation.denoise`) at that spp, where
  ``pyoidn`` is installed (its time, render and denoiser, beside it),
* a ``path`` reference at ``ref_spp`` (two cached halves: its own noise).

Scored per scene: the brightness ratio (mean luminance against the
reference's), relMSE and the relMSE of 8 x 8 pixel block means ("blurred":
low-frequency error, the blotches interpolation leaves) of both, the
equal-time verdict, the times, records and each emitter's route.  Each
scene gets a contact sheet (splat | ``path`` at equal time | reference |
the splat's error map | ``path``'s), and one index page (Markdown) lists
them all; a scene that cannot be rendered right in this variant is listed
with why (it fails to load: polarized or spectral plugins in an RGB
variant, a missing file; or the integrator refuses it).
"""

from __future__ import annotations

import dataclasses
import json
import math
import pathlib
import re

import mitsuba as mi
import numpy as np

from .evaluation import denoise
from .evaluation.metrics import relmse
from .evaluation.timing import timed
from .reference import Reference, cached_halves, render_path
from .settings import split_experimental

BLOCK = 8                # pixels per side of the blocks of the blurred error


@dataclasses.dataclass
class Row:
    """What ``check`` found for one scene."""
    scene: str
    status: str                 # 'ok', 'refused' (with a reason) or 'failed'
    reason: str = ''
    max_depth: int = 0
    size: tuple = ()
    spp: int = 0
    path_spp: int = 0
    seconds: float = 0.0        # the splat's warm render
    first_seconds: float = 0.0  # its first (compiling) render
    path_seconds: float = 0.0
    brightness: float = float('nan')        # mean luminance / the reference's
    path_brightness: float = float('nan')
    relmse: float = float('nan')
    path_relmse: float = float('nan')
    blurred: float = float('nan')
    path_blurred: float = float('nan')
    reference_noise: float = float('nan')
    same_spp_relmse: float = float('nan')   # path at the splat's spp
    same_spp_blurred: float = float('nan')
    oidn_relmse: float = float('nan')       # path + OIDN at path_spp (where pyoidn is installed)
    oidn_blurred: float = float('nan')
    oidn_seconds: float = 0.0
    records: int = 0
    radiance_records: int = 0
    lights: list = dataclasses.field(default_factory=list)
    sheet: str = ''

    @property
    def verdict(self) -> str:
        if self.status != 'ok':
            return ''
        return 'splat' if self.relmse < self.path_relmse else 'path'


def scene_files(targets) -> list:
    """The scene files among ``targets`` (files, or folders searched for
    ``*.xml`` files whose root element is ``<scene>``), sorted."""
    out = []
    for t in targets:
        t = pathlib.Path(t)
        if t.is_dir():
            out += [f for f in sorted(t.rglob('*.xml')) if _is_scene(f)]
        elif t.is_file():
            out.append(t)
        else:
            raise ValueError(f'check: no scene file or folder {t}')
    return out


def _is_scene(path: pathlib.Path) -> bool:
    try:
        head = path.read_text(errors='replace')[:4000]
    except OSError:
        return False
    head = re.sub(r'<!--.*?-->', '', head, flags=re.S)
    m = re.search(r'<([A-Za-z_]+)[\s>]', re.sub(r'<\?.*?\?>', '', head, flags=re.S))
    return bool(m) and m.group(1) == 'scene'


def integrator_depth(scene) -> tuple:
    """``(class name, max_depth)`` of the scene's own integrator (nested
    ones, as an ``aov``'s: the innermost ``max_depth``), from its
    description; the depth ``check`` renders both integrators at: the
    scene's, 2 for ``direct``, 3 where it names none."""
    integrator = scene.integrator()
    if integrator is None:
        return 'none', 3
    kind = integrator.class_name()
    depths = re.findall(r'max_depth\s*=\s*(-?\d+)', str(integrator))
    if kind == 'DirectIntegrator':
        return kind, 2
    if not depths:
        return kind, 3
    d = int(depths[-1])
    return kind, d - (1 << 32) if d >= 1 << 31 else d     # (printed unsigned: -1 is 2^32 - 1)


def _load(path: pathlib.Path, search: list, spp: int, res: int):
    """The scene, loaded with the scene's folder and ``search`` on the file
    resolver (restored after).  A ``$spp`` or ``$res`` the file uses without
    a ``<default>`` is given ``spp`` or ``res`` (other undefined parameters:
    the scene is refused, naming them)."""
    fr = mi.file_resolver()
    saved = [str(p) for p in fr]
    for d in [path.resolve().parent] + [pathlib.Path(s).resolve() for s in search]:
        fr.append(str(d))
    known = {'spp': spp, 'res': res, 'resx': res, 'resy': res}
    args = {}
    try:
        while True:
            try:
                return mi.load_file(str(path), **args)
            except Exception as e:  # noqa: BLE001
                m = re.search(r'undefined parameter: \$(\w+)', str(e))
                if not m or m.group(1) not in known or m.group(1) in args:
                    raise
                args[m.group(1)] = known[m.group(1)]
    finally:
        fr.clear()
        for p in saved:
            fr.append(p)


def _resize(scene, res: int) -> tuple:
    """Scale the first sensor's film so its longer side is ``res``."""
    sensor = scene.sensors()[0]
    w, h = (int(v) for v in sensor.film().size())
    s = res / max(w, h)
    size = (max(1, round(w * s)), max(1, round(h * s)))
    params = mi.traverse(sensor)
    if 'film.size' in params.keys() and size != (w, h):
        params['film.size'] = mi.ScalarVector2u(*size)
        params.update()
    return tuple(int(v) for v in sensor.film().size())


def _luminance(img):
    img = np.asarray(img, np.float64)[..., :3]
    return img @ np.array([0.2126, 0.7152, 0.0722])


def blurred_relmse(img, ref, block: int = BLOCK) -> float:
    """relMSE of the means of ``block`` x ``block`` pixel blocks: the error
    that does not average out over a few pixels (low-frequency blotches)."""
    def down(a):
        a = np.asarray(a, np.float64)[..., :3]
        h, w = a.shape[0] // block * block, a.shape[1] // block * block
        if h == 0 or w == 0:
            return a
        return a[:h, :w].reshape(h // block, block, w // block, block, -1).mean(axis=(1, 3))
    return relmse(down(img), down(ref))


def check_scene(path, res: int = 128, spp: int = 8, ref_spp: int = 1024, search=(),
                out_dir=None, cache_dir=None, params=None) -> Row:
    """One scene through ``check`` (see the module docstring)."""
    path = pathlib.Path(path)
    row = Row(scene=str(path), status='failed')
    try:
        scene = _load(path, list(search), spp, res)
    except Exception as e:  # noqa: BLE001  (the reason is the row's)
        row.status, row.reason = 'refused', 'does not load in ' + mi.variant() + ': ' + \
            _first_line(e)
        return row
    if not scene.sensors():
        row.status, row.reason = 'refused', 'the scene has no sensor (an include file?)'
        return row
    _, row.max_depth = integrator_depth(scene)
    _resize(scene, res)
    return score_scene(scene, row, spp, lambda: _reference(path, scene, row, ref_spp,
                                                           cache_dir), out_dir, params)


def score_scene(scene, row: Row, spp: int, reference, out_dir=None, params=None,
                denoised: bool = True) -> Row:
    """The renders and scores of ``check`` for a loaded ``scene`` (its film
    at the size wanted; ``row`` names it and holds its ``max_depth``):
    ``reference()`` gives its :class:`Reference`, the contact sheet goes to
    ``out_dir`` as ``<stem of row.scene>.png``; ``denoised``: path + OIDN
    too, where ``pyoidn`` is installed."""
    row.spp = spp
    row.size = tuple(int(v) for v in scene.sensors()[0].film().size())
    try:
        splat = mi.load_dict({'type': 'radiance_cache_splat', 'max_depth': row.max_depth,
                              **split_experimental(params or {})})
        # (integrator.render: its errors reach here as they are raised;
        # mi.render's differentiable wrapper would turn them into another)
        _, row.first_seconds = timed(lambda: splat.render(scene, seed=0, spp=spp))
        splat.clear_cache()
        img, row.seconds = timed(lambda: splat.render(scene, seed=1, spp=spp))
    except Exception as e:  # noqa: BLE001
        row.status, row.reason = 'refused', _first_line(e)
        return row
    st = splat.stats
    row.records, row.radiance_records = st['records'], st['radiance_records']
    row.lights = [f"{r['type']}: {r['route']}" for r in st['lights']]
    # path at equal time (its spp from a warm timed render at spp)
    pth = mi.load_dict({'type': 'path', 'max_depth': row.max_depth})
    mi.render(scene, integrator=pth, spp=1, seed=7)
    same, t = timed(lambda: mi.render(scene, integrator=pth, spp=spp, seed=8))
    row.path_spp = max(1, int(round(spp * row.seconds / max(t, 1e-9))))
    ref_img, row.path_seconds = timed(lambda: mi.render(scene, integrator=pth,
                                                         spp=row.path_spp, seed=9))
    ref = reference()
    row.reference_noise = ref.noise()
    r = ref.image
    row.brightness = _ratio(_luminance(img).mean(), _luminance(r).mean())
    row.path_brightness = _ratio(_luminance(ref_img).mean(), _luminance(r).mean())
    row.relmse, row.path_relmse = relmse(img, r), relmse(ref_img, r)
    row.blurred, row.path_blurred = blurred_relmse(img, r), blurred_relmse(ref_img, r)
    row.same_spp_relmse, row.same_spp_blurred = relmse(same[..., :3], r), blurred_relmse(same, r)
    if denoised and denoise.available():
        denoise.path_denoised(scene, 1, row.max_depth)                # (compiles)
        oidn, row.oidn_seconds = denoise.path_denoised(scene, row.path_spp, row.max_depth, 9)
        row.oidn_relmse, row.oidn_blurred = relmse(oidn, r), blurred_relmse(oidn, r)
    if not np.all(np.isfinite(img)):
        row.status, row.reason = 'failed', 'non-finite pixels in the image'
    else:
        row.status = 'ok'
    if out_dir is not None:
        sheet = pathlib.Path(out_dir) / f'{pathlib.Path(row.scene).stem}.png'
        row.sheet = str(contact_sheet(sheet, img, ref_img, r))
    return row


def _ratio(a, b) -> float:
    """a / b, 1 where both are 0 (a black scene renders right black)."""
    a, b = float(a), float(b)
    return 1.0 if a == b == 0 else a / b if b > 0 else float('inf')


def _reference(path, scene, row, ref_spp, cache_dir) -> Reference:
    """The ``path`` reference of the scene as resized, as two halves cached
    under the reference cache (keyed by the file's text, size, spp, depth)."""
    from .reference import DEFAULT_DIR, reference_key
    cache = pathlib.Path(cache_dir or DEFAULT_DIR) / 'check'
    key = reference_key(path, max(row.size), ref_spp, row.max_depth)
    files = [cache / f'{path.stem}_{row.size[0]}x{row.size[1]}_{key}_{h}.exr' for h in 'ab']
    halves = cached_halves(files, lambda i: render_path(scene, max(1, ref_spp // 2),
                                                        row.max_depth, seed=11 + i)[..., :3])
    halves = [h[..., :3] for h in halves]
    return Reference(halves[0], halves[1], ref_spp)


def _first_line(e: BaseException) -> str:
    """What went wrong, in one line: Mitsuba's messages put the plugin's own
    at the end, after the parser's context and a traceback."""
    lines = [ln.strip() for ln in str(e).splitlines() if ln.strip()]
    if not lines:
        return type(e).__name__
    for ln in reversed(lines):
        if not ln.startswith(('File "', 'Traceback')):
            return ln[:300]
    return lines[-1][:300]


def _tonemap(img, scale):
    return (np.clip(np.asarray(img, np.float64)[..., :3] * scale, 0, 1) ** (1 / 2.2) * 255
            ).astype(np.uint8)


def _error_map(img, ref):
    """Per-pixel relative squared error on a log scale (1e-4 .. 1), as a
    black-red-yellow-white ramp."""
    e = np.mean((np.asarray(img, np.float64)[..., :3] - ref) ** 2, axis=-1) / \
        (np.mean(np.asarray(ref, np.float64), axis=-1) ** 2 + 1e-2)
    t = np.clip((np.log10(np.maximum(e, 1e-12)) + 4) / 4, 0, 1)
    rgb = np.stack([np.clip(3 * t, 0, 1), np.clip(3 * t - 1, 0, 1), np.clip(3 * t - 2, 0, 1)],
                   -1)
    return (rgb * 255).astype(np.uint8)


def contact_sheet(file: pathlib.Path, splat, path_img, ref) -> pathlib.Path:
    """splat | path at equal time | reference | error maps of both, as a PNG."""
    lum = _luminance(ref)
    scale = 1.0 / max(float(np.percentile(lum, 99.5)), 1e-6)
    gap = np.full((ref.shape[0], 2, 3), 255, np.uint8)
    parts = [_tonemap(splat, scale), _tonemap(path_img, scale), _tonemap(ref, scale),
             _error_map(splat, ref), _error_map(path_img, ref)]
    sheet = np.concatenate(sum(([p, gap] for p in parts), [])[:-1], axis=1)
    file.parent.mkdir(parents=True, exist_ok=True)
    mi.Bitmap(np.ascontiguousarray(sheet)).write(str(file))
    return file


def index(rows: list, file: pathlib.Path, settings: dict) -> pathlib.Path:
    """The Markdown index of a check: one row per scene, then the refused."""
    ok = [r for r in rows if r.status == 'ok']
    lines = [f'# mi_splat check: {len(rows)} scenes', '',
             f'{settings}', '',
             f'{sum(r.verdict == "splat" for r in ok)} of {len(ok)} rendered scenes: the splat '
             'has the lower relMSE at equal time.  Columns: brightness = mean luminance / '
             "the reference's; blurred = relMSE of 8 x 8 block means; the reference's own "
             'noise beside them.  Sheets: splat | path at equal time | reference | error '
             'maps (splat, path); path + OIDN: path at the same spp denoised (its time '
             'beside it).', '',
             '| scene | size | depth | brightness (path) | relMSE splat / path | blurred '
             'splat / path | ref. noise | verdict | path + OIDN relMSE, blurred (s) | '
             'splat s (first) | path spp | records | lights |', '|' + '---|' * 13]
    for r in ok:
        sheet = f'[{pathlib.Path(r.scene).stem}]({pathlib.Path(r.sheet).name})' if r.sheet \
            else pathlib.Path(r.scene).stem
        lines.append(
            f'| {sheet} | {r.size[0]}x{r.size[1]} | {r.max_depth} | {r.brightness:.3f} '
            f'({r.path_brightness:.3f}) | {r.relmse:.2e} / {r.path_relmse:.2e} | '
            f'{r.blurred:.2e} / {r.path_blurred:.2e} | {r.reference_noise:.1e} | '
            f'**{r.verdict}** | {r.oidn_relmse:.2e}, {r.oidn_blurred:.2e} ({r.oidn_seconds:.2f}) | '
            f'{r.seconds:.2f} ({r.first_seconds:.1f}) | {r.path_spp} | '
            f'{r.records} + {r.radiance_records} | {"; ".join(r.lights)} |')
    bad = [r for r in rows if r.status != 'ok']
    if bad:
        lines += ['', '## Not rendered right, and why', '']
        lines += [f'* `{pathlib.Path(r.scene).name}` ({r.status}): {r.reason}' for r in bad]
    file.parent.mkdir(parents=True, exist_ok=True)
    file.write_text('\n'.join(lines) + '\n')
    return file


def _check_task(path: str, res, spp, ref_spp, search, out, cache_dir, variant) -> Row:
    """One scene's row, in this process or on a cluster worker (a scene's
    failure is its row)."""
    from .cluster import setup_worker
    setup_worker(variant)
    try:
        return check_scene(path, res, spp, ref_spp, search, out, cache_dir)
    except Exception as e:  # noqa: BLE001
        return Row(scene=str(path), status='failed', reason=_first_line(e))


def run(targets, res: int = 128, spp: int = 8, ref_spp: int = 1024, search=(), out_dir='out/check',
        show_progress: bool = True, cache_dir=None, cluster: str | None = None) -> list:
    """``check`` over every scene of ``targets``; writes the sheets and
    ``index.md`` into ``out_dir``; returns the rows.  ``cluster``
    (:mod:`mi_splat.cluster`): one task per scene across a Dask cluster,
    each timing the splat and ``path`` on its own worker (the paths are
    resolved there: a shared file system)."""
    from .cluster import client, map_tasks
    files = scene_files(targets)
    out = pathlib.Path(out_dir).resolve()
    search = [str(pathlib.Path(d).resolve()) for d in search]
    tasks = [(str(pathlib.Path(f).resolve()), res, spp, ref_spp, search, out, cache_dir,
              mi.variant()) for f in files]
    rows = [None] * len(files)
    with client(cluster) as c:
        for i, row in map_tasks(c, _check_task, tasks, 'check', show_progress):
            rows[i] = row
    index(rows, out / 'index.md', {'res': res, 'spp': spp, 'ref_spp': ref_spp,
                                   'variant': mi.variant()})
    return rows


def as_json(rows: list) -> str:
    def clean(v):
        return None if isinstance(v, float) and not math.isfinite(v) else v
    return json.dumps([{**{k: clean(v) for k, v in dataclasses.asdict(r).items()},
                        'verdict': r.verdict} for r in rows], indent=1)
