"""The integrator's parameters: one table, validated once.

:data:`PARAMETERS` lists every parameter of ``radiance_cache_splat`` with its
type, default, bounds and documentation.  Everything else comes from it: the
integrator reads its properties with :func:`read` (a frozen
:class:`Settings`), ``parameters()`` returns :meth:`Settings.as_dict`, the
plugin docstring's parameter table is :func:`rst_table` and the parameter
test walks the table.  Bad values raise ``ValueError`` naming the parameter,
at load time.
"""

from __future__ import annotations

import dataclasses
import math
import textwrap
from dataclasses import dataclass

import mitsuba as mi
import numpy as np

from . import denoiser, hsh, lights
from .hemisphere import HESSIAN_SCALE
from .records import SECTORS

# min_radius='auto': this many pixels at a film of 1000 x 1000, scaled by the
# square root of the film's size (docs/measurements.md, "The joint chart")
MIN_RADIUS_AT_1000 = 8.0

# direct_filter='auto': this radius in pixels at a film of 1000 x 1000, scaled
# as min_radius
DIRECT_FILTER_AT_1000 = 4.0


def direct_rays_per_sample(value, spp: int, sampled: bool, film_size=(256, 256)) -> int:
    """The ``direct_supersampling`` of a render at ``spp`` on a film of
    ``film_size`` (width, height): the number itself, or for ``'auto'``
    round(8 sqrt(256 / (side spp))), side = sqrt(width height), within
    [1, 8] where an emitter is ``sampled`` (its light is noisy), within
    [1, 4] where none is (the direct light is exact: only its edges need
    rays).

    Splitting: a sample's direct rays are worth their cost while the rest of
    the sample (its G-buffer ray, its share of the records, the splat)
    costs more, and the best count goes as the square root of that cost.
    A sample's share of the records falls as 1 / spp and, as the records
    are few per pixel, as about 1 / side.  The 8 at 256^2 and 1 spp, and
    the halving from 256^2 to 1024^2, are measured (docs/measurements.md,
    "Direct rays per sample")."""
    if value != 'auto':
        return int(value)
    side = math.sqrt(max(1.0, float(film_size[0]) * float(film_size[1])))
    d = 8.0 * math.sqrt(256.0 / (side * max(spp, 1)))
    return int(min(8 if sampled else 4, max(1, round(d))))


def direct_filter_pixels(value, film_size) -> int:
    """The ``direct_filter`` radius for a film of ``film_size`` (width,
    height): the number itself, or for ``'auto'`` round(DIRECT_FILTER_AT_1000
    sqrt(sqrt(width height) / 1000)) (4 at 1000^2, 3 at 512^2, 2 at 256^2,
    1 at 128^2): a penumbra's width in pixels goes as the image's, and a
    filter as wide at a small image would reach across the light's own
    changes (measured in docs/measurements.md, issue 30)."""
    if value != 'auto':
        return int(value)
    return int(round(_scaled_from_1000(DIRECT_FILTER_AT_1000, film_size)))


def _scaled_from_1000(at_1000: float, film_size) -> float:
    """``at_1000`` pixels at a film of 1000 x 1000, scaled by the square
    root of the film's side sqrt(width height) over 1000."""
    side = math.sqrt(float(film_size[0]) * float(film_size[1]))
    return at_1000 * math.sqrt(side / 1000.0)


def min_radius_pixels(value, film_size) -> float:
    """The ``min_radius`` in pixels for a film of ``film_size`` (width,
    height): the number itself, or for ``'auto'`` MIN_RADIUS_AT_1000
    sqrt(sqrt(width height) / 1000)."""
    if value != 'auto':
        return float(value)
    return _scaled_from_1000(MIN_RADIUS_AT_1000, film_size)


AOV_LAYERS = ('direct', 'indirect', 'glossy', 'irradiance', 'weight', 'records', 'albedo',
              'normal')


@dataclass(frozen=True)
class Param:
    """One parameter: ``kind`` is ``float``, ``int``, ``bool`` or ``str``;
    ``lo``/``hi`` bound numbers (``lo`` may name another parameter),
    ``lo_open`` excludes ``lo``, ``exclude`` lists forbidden values (with
    ``rule`` as the error's wording), ``choices`` the accepted strings and
    ``auto`` lets a number parameter be the string ``'auto'`` (a ``lo``
    naming an ``'auto'`` parameter then only asks for a positive value at
    load time)."""
    name: str
    kind: type
    default: object
    doc: str
    lo: float | str | None = None
    hi: float | None = None
    lo_open: bool = False
    exclude: tuple = ()
    rule: str = ''
    choices: tuple = ()
    auto: bool = False
    items: tuple = ()     # a ``str`` parameter that is a comma-separated list of these
    experimental: bool = False  # set through ``experimental``, not documented in the table

    def read(self, props, values: dict):
        """The validated value of this parameter in ``props`` (Mitsuba
        properties or a dict); ``values`` holds the parameters read so far."""
        value = props.get(self.name, self.default)
        if self.auto and value == 'auto':
            return value
        if self.kind is bool:
            if not isinstance(value, bool):
                raise ValueError(f"{self._who} must be a boolean, got {value!r}")
            return value
        if self.kind is str:
            return self._read_str(value)
        return self._read_number(value, values)

    @property
    def _who(self) -> str:
        return f"radiance_cache_splat: '{self.name}'"

    def _read_str(self, value):
        if self.items:
            if not isinstance(value, str):
                raise ValueError(f"{self._who} must be a comma-separated string, got {value!r}")
            names = [v.strip() for v in value.split(',') if v.strip()]
            bad = [v for v in names if v not in self.items]
            if bad or len(set(names)) != len(names):
                raise ValueError(f"{self._who} must list distinct names among "
                                 f"{', '.join(self.items)}, got {value!r}")
            return ','.join(names)
        if value not in self.choices:
            raise ValueError(f"{self._who} must be one of "
                             f"{', '.join(repr(c) for c in self.choices)}, got {value!r}")
        return value

    def _read_number(self, value, values):
        kind = self.kind
        if isinstance(value, bool) or not isinstance(value, (int, float)) or \
                (kind is int and not float(value).is_integer()):
            what = 'an integer' if kind is int else 'a number'
            if self.auto:
                what += " or 'auto'"
            raise ValueError(f"{self._who} must be {what}, got {value!r}")
        value = kind(value)
        lo = values[self.lo] if isinstance(self.lo, str) else self.lo
        lo_open = self.lo_open
        if lo == 'auto':            # (resolved at render time, where it is clipped)
            lo, lo_open = 0.0, True
        low = lo is not None and (value < lo or (lo_open and value == lo))
        high = self.hi is not None and value > self.hi
        if not np.isfinite(value) or low or high:
            lo_s = '' if lo is None else (f'> {lo}' if lo_open else f'>= {lo}')
            if isinstance(self.lo, str):
                lo_s += f" (its '{self.lo}')"
            hi_s = '' if self.hi is None else f'<= {self.hi}'
            raise ValueError(f"{self._who} must be "
                             f"{' and '.join(s for s in (lo_s, hi_s) if s)}, got {value!r}")
        if value in self.exclude:
            raise ValueError(f"{self._who} must be {self.rule}, got {value!r}")
        return value

    def rst(self) -> str:
        """This parameter's row of a Mitsuba ``pluginparameters`` table."""
        kind = {float: '|float|', int: '|int|', bool: '|bool|', str: '|string|'}[self.kind]
        if self.auto:
            kind += ' or |string|'
        if self.kind is bool:
            default = '|true|' if self.default else '|false|'
        elif isinstance(self.default, str):
            default = f"``'{self.default}'``" if self.default else 'none'
        else:
            default = f'{self.default:g}' if isinstance(self.default, float) else str(self.default)
        text = textwrap.wrap(f'{self.doc} (Default: {default})', 68)
        pad = '         '
        return '\n'.join([f'     * - {self.name}', f'       - {kind}', f'       - {text[0]}']
                         + [pad + line for line in text[1:]])


PARAMETERS = (
    Param('accuracy', float, 0.15, lo=0.0, hi=1.0, lo_open=True, doc=(
        "The accuracy a of Eqs. (2)-(4) and (10), in (0, 1]: a record k "
        "contributes at p only if its weight w_k(p) >= 1/a, so its sphere of influence "
        "has radius a R_k. Smaller is more accurate and makes more records.")),
    Param('max_depth', int, 3, lo=-1, exclude=(0,), rule='-1 (infinite) or >= 1', doc=(
        "Longest path depth, as in Mitsuba's ``path`` (-1 is infinite). 1: only visible "
        "emitters; 2: direct light; 3: direct light plus the first indirect bounce from "
        "the records (the paper's setting); larger values let the records gather further "
        "bounces with ``path``.")),
    Param('hemisphere_samples', int, 512, lo=8, hi=65536, doc=(
        "Rays per record, stratified as M x 2M cells (rounded to that shape); at most "
        "65536 (a record's rays are one wavefront: 2^22 lanes hold 64 records of 65536). "
        "The default "
        "was chosen on the speed-against-accuracy chart of the sun-and-sky Sponza "
        "(``docs/charts/sponza_sun_sky_512.png``).")),
    Param('min_radius', float, 'auto', lo=0.0, lo_open=True, auto=True, doc=(
        "Smallest splat radius a R_k of a record, in pixels at the record's depth in the "
        "view that created it (screen-space clamping of R_k, Tabellion and Lamorlette "
        "2004): it bounds the record count in concave corners, where R_k tends to zero. "
        "It holds along the short axis of the record's projected disc too, for surfaces "
        "seen at up to 60 degrees from the view (``mi_splat.gbuffer.GRAZING_COS``), so "
        "that records seen at an angle are not slivers. ``'auto'``: "
        f"{MIN_RADIUS_AT_1000:g} sqrt(s / 1000) pixels for a film of s = sqrt(width x "
        "height) pixels (8 at 1000 x 1000, 5.7 at 512 x 512, 2.9 at 128 x 128; at most "
        "``max_radius``): the clamp's best size on the speed-against-accuracy chart grows "
        "as the square root of the image's (docs/measurements.md).")),
    Param('grazing_bound', float, 6.7, lo=0.0, doc=(
        "Irradiance records' R_k at most this times the distance to the nearest surface "
        "the record's rays meet below 45 degrees' elevation (a soft minimum, never above "
        "the nearest), so that its reach a R_k is at most a times this times that "
        "distance: an open floor's records stop short of the contact lines around them "
        "(column bases, wall feet), where the harmonic mean hardly sees the occluder and "
        "the floor would come out too bright. The bound is on R_k, not on the reach, so "
        "the accuracy a scales it as it scales the rest. 0 turns it off. The default (a "
        "reach of at most that distance at a = 0.15) was chosen with ``sector_bound`` and "
        "``min_radius`` on the joint chart of five scenes (docs/measurements.md).")),
    Param('sector_bound', float, 2.0, lo=0.0, doc=(
        f"Irradiance records' reach, toward each of {SECTORS} azimuth sectors of their tangent "
        "plane, at most this times the distance to the nearest surface their rays meet "
        "there below 45 degrees' elevation (the soft minimum of ``grazing_bound``), "
        "applied after the screen-space clamps: a record stops at a ledge, a step or a "
        "wall foot in the directions where it saw one, and keeps its reach in the "
        "others (where ``grazing_bound`` shrinks it in all). Against the light that "
        "records held at ``min_radius`` leak across thin occluders. 0 turns it off.")),
    Param('hessian_scale', float, HESSIAN_SCALE, lo=0.0, lo_open=True, doc=(
        "Irradiance records' R_k in units of their Hessian length sqrt(2 E / lambda), "
        "lambda the largest second derivative of the record's irradiance (luminance) in "
        "its tangent plane, estimated from its rays (``mi_splat.irradiance_records``): "
        "the distance at which the first-order extrapolation of Eq. (8) errs by "
        "|x^T H x| / 2 = E, so that the reach a R_k errs by about (a x this)^2 of E. "
        "Records shrink where the light curves (shadows of indirect light, bright "
        "patches, occluders' edges) and grow where it is flat, whatever the distance to "
        "the geometry (Ward's harmonic mean distance, the paper's rule, which radiance "
        "records keep). The default was chosen on time x error at 1000^2 (Cornell box) "
        "and 512^2 (sun-and-sky Sponza) (docs/decisions/radius-rules.md).")),
    Param('max_radius', float, 64.0, lo='min_radius', doc=(
        "Largest splat radius a R_k in pixels; it keeps open regions from being covered "
        "by a few blotchy records.")),
    Param('gradients', bool, True, doc=(
        "Extrapolate records with their rotational and translational gradients (Eq. 8).")),
    Param('normal_weight', float, 0.25, lo=0.0, hi=1.0, lo_open=True, doc=(
        "kappa, the weight of Eq. (2)'s normal term for irradiance records: w_k = 1 / "
        "(|p - p_k| / R_k + kappa sqrt(1 - n . n_k)). 1 is the paper. With ``gradients`` "
        "the rotational gradient removes the first-order change of E with the normal, "
        "so kappa < 1 lets records reach further round curved surfaces (a = 0.1 and "
        "kappa = 0.25 admit 33 degrees between normals, the paper's kappa = 1 8 degrees); "
        "without gradients kappa is 1 whatever is set. The default was chosen on the "
        "speed-against-accuracy chart (docs/measurements.md).")),
    Param('direct_light', str, 'auto', choices=lights.MODES, doc=(
        "How each emitter's light is estimated (:mod:`mi_splat.lights`; "
        "``stats['lights']`` says where each went). ``'auto'``: delta lights (point, "
        "spot, directional) evaluated exactly, one shadow ray per light and sample "
        f"(above {lights.MAX_EXACT} of them: sampled); environment emitters through the "
        "cache (escaping record rays gather them); area lights sampled with MIS, "
        "stratified across each pixel's samples. ``'exact'``: as ``'auto'`` but "
        "environments sampled too; ``'sample'``: every emitter sampled, as in Mitsuba's "
        "``direct``; ``'cache'``: as ``'auto'``, and area lights through the cache too.")),
    Param('direct_supersampling', int, 'auto', lo=1, hi=64, auto=True, doc=(
        "Camera rays per pixel sample for the visible emission and the direct light: the "
        "direct light, where an image's contrast is (shadow edges, lights seen "
        "directly), anti-aliases on that many times more samples than the cached light, "
        "which is smooth, needs. ``'auto'``: round(8 sqrt(256 / (side spp))) for a "
        "film of side sqrt(width height), at most 8 where an emitter is sampled (area "
        "lights: their light is noisy) and 4 where every emitter is exact or cached (with "
        "an area light: 8, 4, 2 rays at 1, 4, 16 spp at 256^2; 4, 2 at 1, 4 spp at "
        "1024^2): the best time x error of the charts at 256^2, 512^2 and 1024^2 "
        "(docs/measurements.md, \"Direct rays per sample\"); ``stats['direct_supersampling']`` "
        "says which.")),
    Param('direct_refine', float, 1e-2, lo=0.0, doc=(
        "Adaptive anti-aliasing of the direct light: a pixel whose direct-light rays "
        "disagree, so that their mean's relative variance, Var / (N (mean^2 + 0.01)) "
        "from its own N rays (luminance), exceeds this, gets 3 N more rays, continuing its "
        "stratified sequence (shadow edges, silhouettes, penumbrae; "
        "``stats['direct_refined']`` counts the pixels). 0 turns it off. The default was "
        "chosen on time x error over the benchmark scenes (docs/measurements.md), and "
        "halved from 0.002 once the Hessian radii left the direct light the largest part of "
        "the Cornell boxes' error, then raised to 0.01 with ``direct_filter``, which takes "
        "the penumbrae' noise that refinement paid for (docs/measurements.md, issue 30).")),
    Param('direct_filter', int, 'auto', lo=0, hi=16, auto=True, doc=(
        "Radius in pixels of the cross-bilateral filter over the sampled emitters' "
        "diffuse direct light (:mod:`mi_splat.direct_filter`: demodulated by the rays' "
        "albedo, averaged over neighbouring pixels of the same surface, by mean normal and "
        "tangent plane, and only between pixels whose difference their own rays' noise "
        "explains): a penumbra's and a near light's per-pixel "
        "noise, which the light itself does not have. ``'auto'``: 4 sqrt(s / 1000) pixels, "
        "rounded, for a film of s = sqrt(width x height) pixels (4 at 1000 x 1000, 1 at "
        "128 x 128). 0 turns it off. The default was chosen on time x error "
        "(docs/measurements.md, issue 30).")),
    Param('emitter_samples', int, 1, lo=0, doc=(
        "Light samples per direct-light ray for the sampled emitters, as in Mitsuba's "
        "``direct`` integrator.")),
    Param('bsdf_samples', int, 1, lo=0, doc=(
        "BSDF samples per direct-light ray for the sampled emitters.")),
    Param('hide_emitters', bool, False, doc="Hide directly visible emitters."),
    Param('max_records', int, 500_000, lo=1, doc=(
        "Most records of each kind the cache may hold; placement stops there and "
        "reports the samples left uncovered (``stats['uncovered']``).")),
    Param('max_passes', int, 64, lo=1, doc="Most placement passes per render."),
    Param('min_cell', float, 0.75, lo=0.0, lo_open=True, doc=(
        "The last placement passes' spacing, in units of the smallest splat radius "
        "(``mi_splat.placement``: picks closer than a record's radius mostly cover each "
        "other's samples; measured in docs/measurements.md, \"Fewer records\").")),
    Param('placement', str, 'parallel', choices=('parallel', 'sequential'), doc=(
        "``'parallel'``: passes of well-separated records computed in batches; "
        "``'sequential'``: the paper's pixel-by-pixel scan, one record at a time (a "
        "reference for small images only).")),
    Param('weighting', str, 'paper', choices=('paper', 'smooth'), doc=(
        "``'paper'``: accumulate w_k of Eq. (2), which jumps from 1/a to 0 at the edge "
        "of a record's sphere (the seams of classic irradiance caching can show as "
        "discs); ``'smooth'``: accumulate ``w_k - 1/a``, which falls to zero there, so "
        "no seam shows, for a few percent more relMSE (fewer records share each point). "
        "Both use the test of Eq. (3).")),
    Param('radiance_accuracy', float, 0.2, lo=0.0, hi=1.0, lo_open=True, doc=(
        "The accuracy of radiance records (glossy surfaces), in (0, 1]; the paper uses "
        "0.25 and 0.2.")),
    Param('hsh_order', int, 'auto', lo=1, hi=hsh.MAX_ORDER, auto=True, doc=(
        "HSH order of radiance records and BRDF projections. ``'auto'``: per glossy "
        "BSDF, the smallest order that keeps 95% of its lobe's energy (up to "
        "``max_hsh_order``; sharper lobes are traced); a number forces that order on "
        "every glossy BSDF.")),
    Param('max_hsh_order', int, 10, lo=1, hi=hsh.MAX_ORDER, doc=(
        "Highest order ``'auto'`` may choose (the paper uses up to 10).")),
    Param('trace_samples', int, 4, lo=1, doc=(
        "BSDF samples per pixel sample for glossy lobes too sharp for the cache, and for "
        "specular (delta) reflection: their indirect light is traced rather than "
        "interpolated. 4 (1 before) from the documentation scenes at 128 px and equal time: "
        "the error of glass, metals and coatings 7-70% lower for 5-60% more time; adaptive "
        "refinement of the noisy pixels lost to it (docs/measurements.md).")),
    Param('chain_gather', bool, True, doc=(
        "With ``max_depth`` > 3: where a traced lobe (a mirror, glass) leads the camera "
        "path to a surface the irradiance records cover, take its diffuse light beyond "
        "one bounce from the records by a gather (a spatial lookup, Eqs. 1 and 8) "
        "instead of tracing ``path`` on; its other lobes are still traced. (The records "
        "hold the bounces of a first camera hit: the chain's vertex gets up to one "
        "bounce more than ``max_depth``.)")),
    Param('band_samples', int, 1 << 22, lo=1 << 12, hi=1 << 31, doc=(
        "Most image samples rendered at once: a film with more is rendered in "
        "horizontal bands of whole rows that share the record caches (a band's records "
        "serve the next), so that memory stays bounded whatever the image size (at most "
        "75 bytes per sample of a band are resident while it renders, 135 on glossy "
        "surfaces, measured by benchmarks/memory.py). Films that sample their filter's "
        "border render in one band.")),
    Param('stage_timing', bool, True, doc=(
        "Synchronise the device at the end of each stage so that "
        "``stats['seconds']`` gives each stage's own time (Dr.Jit runs kernels "
        "asynchronously); off, only its ``'total'`` is meaningful, and renders run "
        "without the pauses.")),
    Param('aovs', str, '', items=AOV_LAYERS, doc=(
        "Layers output as AOVs after the film's RGB(A) channels, comma-separated: "
        "``direct`` (visible emission and direct light), ``indirect`` (the cached "
        "bounce), ``glossy`` (its glossy part), ``irradiance`` (the normalised splat "
        "buffer), ``weight`` (the sum of record weights), ``records`` (record centres "
        "per pixel), ``albedo`` and ``normal`` (the G-buffer's diffuse reflectance and "
        "shading normal, pixel means: a denoiser's guides). Three-channel layers are "
        "named ``<layer>.R/G/B``.")),
    Param('denoise', bool, False, doc=(
        "Denoise the image with Intel Open Image Denoise (``pip install "
        "'mi_splat[denoise]'``; without it the plugin refuses at load), guided by the "
        "G-buffer's own albedo and normals (no render of guides): the direct light and "
        "traced lobes are per-pixel Monte Carlo, the cached light is smooth. Off by "
        "default: at the charts' defaults it wins only where those parts' noise "
        "outweighs the denoiser's time (docs/decisions/splat-denoising.md); "
        "``stats['seconds']['denoise']`` is its time.")),
)


# The documented parameters are the table's first rows; the rest are typed
# internal settings: levers chosen on the charts (their defaults are the
# charts' winners) and switches that tests and benchmarks compare, set only
# through the one documented parameter ``experimental`` ("name=value, ...").
EXPERIMENTAL = ('min_radius', 'max_radius', 'grazing_bound', 'sector_bound', 'hessian_scale',
                'normal_weight',
                'gradients', 'weighting', 'placement', 'min_cell', 'max_passes',
                'direct_supersampling', 'direct_refine', 'direct_filter', 'trace_samples', 'hsh_order',
                'max_hsh_order', 'chain_gather', 'band_samples', 'stage_timing')

PARAMETERS = tuple(dataclasses.replace(p, experimental=p.name in EXPERIMENTAL)
                   for p in PARAMETERS)
DOCUMENTED = tuple(p for p in PARAMETERS if not p.experimental) + (Param(
    'experimental', str, '', doc=(
        "Internal settings for benchmarks and tests, as ``'name=value, ...'`` (their "
        "defaults were chosen on the charts of docs/measurements.md; "
        "docs/parameters.md lists them): " + ', '.join(f'``{n}``' for n in EXPERIMENTAL)
        + ". An unknown name is an error.")),)
_BY_NAME = {p.name: p for p in PARAMETERS}
assert set(EXPERIMENTAL) <= set(_BY_NAME)


def _check_both_direct_strategies(v):
    if v['emitter_samples'] + v['bsdf_samples'] == 0:
        raise ValueError("radiance_cache_splat: 'emitter_samples' and 'bsdf_samples' "
                         "cannot both be 0")


def _check_denoiser(v):
    if v['denoise']:
        denoiser.require()


CHECKS = (_check_both_direct_strategies, _check_denoiser)   # rules over several parameters


def _field_type(p: Param):
    return (p.kind | str) if p.auto else p.kind


@dataclass(frozen=True)
class _SettingsBase:
    def as_dict(self) -> dict:
        """The documented parameters, and ``experimental`` with the internal
        settings that differ from their defaults: what ``mi.load_dict``
        takes to make the same integrator."""
        out = {p.name: getattr(self, p.name) for p in PARAMETERS if not p.experimental}
        out['experimental'] = format_experimental(
            {n: getattr(self, n) for n in EXPERIMENTAL if getattr(self, n) != _BY_NAME[n].default})
        return out

    @property
    def aov_layers(self) -> tuple:
        return tuple(n for n in self.aovs.split(',') if n)


Settings = dataclasses.make_dataclass(
    'Settings', [(p.name, _field_type(p)) for p in PARAMETERS], bases=(_SettingsBase,),
    frozen=True, namespace={'__doc__': 'The validated parameters and internal settings of '
                            'one integrator (see PARAMETERS).'})


def format_experimental(values: dict) -> str:
    """``{'min_radius': 4.0}`` as the ``experimental`` string ``'min_radius=4.0'``."""
    def text(v):
        return ('true' if v else 'false') if isinstance(v, bool) else str(v)
    return ', '.join(f'{k}={text(v)}' for k, v in values.items())


def split_experimental(params: dict) -> dict:
    """``params`` (parameters and internal settings by name, as benchmarks
    and tests write them) as plugin parameters: the internal settings joined
    into ``experimental``."""
    out = {k: v for k, v in params.items() if k not in EXPERIMENTAL}
    internal = {**parse_experimental(out.pop('experimental', '')),
                **{k: v for k, v in params.items() if k in EXPERIMENTAL}}
    if internal:
        out['experimental'] = format_experimental(internal)
    return out


def parse_experimental(text) -> dict:
    """The ``experimental`` string as typed values (unvalidated: :func:`read`
    checks them against their :class:`Param`)."""
    if not isinstance(text, str):
        raise ValueError("radiance_cache_splat: 'experimental' must be a string "
                         f"'name=value, ...', got {text!r}")
    out = {}
    for item in (t.strip() for t in text.split(',')):
        if not item:
            continue
        name, eq, value = (t.strip() for t in item.partition('='))
        if not eq or name not in EXPERIMENTAL:
            raise ValueError(f"radiance_cache_splat: 'experimental' entry {item!r}: expected "
                             f"name=value with name one of {', '.join(EXPERIMENTAL)}")
        kind = _BY_NAME[name].kind
        if kind is bool and value.lower() in ('true', 'false'):
            out[name] = value.lower() == 'true'
        elif kind in (int, float) and value != 'auto':
            try:
                out[name] = float(value) if kind is float or '.' in value or 'e' in value \
                    else int(value)
            except ValueError:
                out[name] = value       # (the Param's check names it)
        else:
            out[name] = value
    return out


def read(props=None) -> Settings:
    """Validated :class:`Settings` from Mitsuba properties (or a dict).  A
    name that is neither a documented parameter nor Mitsuba's own (``type``,
    ``id``) is refused; an internal setting given as a parameter says how to
    pass it."""
    props = props if props is not None else mi.Properties()
    documented = {p.name for p in DOCUMENTED}
    for key in props.keys():
        if key in EXPERIMENTAL:
            raise ValueError(f"radiance_cache_splat: '{key}' is an internal setting: pass it "
                             f"as 'experimental': '{key}=...'")
        if key not in documented and key not in ('type', 'id'):
            raise ValueError(f"radiance_cache_splat: unknown parameter '{key}' (the parameters "
                             f"are {', '.join(sorted(documented))})")
    internal = parse_experimental(props.get('experimental', ''))
    values = {}
    for p in PARAMETERS:
        values[p.name] = p.read(internal if p.experimental else props, values)
    for check in CHECKS:
        check(values)
    return Settings(**values)


def rst_table() -> str:
    """The ``pluginparameters`` table of the plugin's docstring."""
    return '.. pluginparameters::\n\n' + '\n\n'.join(p.rst() for p in DOCUMENTED) + '\n'


def markdown_table(params=None) -> str:
    """The parameter table as Markdown (``docs/parameters.md``)."""
    rows = ['| name | type | default | meaning |', '|---|---|---|---|']
    for p in (DOCUMENTED if params is None else params):
        kind = f'{p.kind.__name__} or `auto`' if p.auto else p.kind.__name__
        default = f'`{p.default!r}`' if isinstance(p.default, str) else f'`{p.default}`'
        rows.append(f'| `{p.name}` | {kind} | {default} | {p.doc.replace("|", "/")} |')
    return '\n'.join(rows) + '\n'


if __name__ == '__main__':   # python -m mi_splat.settings > docs/parameters.md
    print('# Parameters of `radiance_cache_splat`\n\nGenerated from '
          '`mi_splat/settings.py` (`python -m mi_splat.settings > docs/parameters.md`); '
          'invalid values raise a clear error when the scene or dict is loaded.\n')
    print(markdown_table(), end='')
    print('\n## Internal settings (`experimental`)\n\nSet as `\'experimental\': '
          '\'name=value, ...\'` by benchmarks and tests; the defaults are the charts\' '
          'winners (docs/measurements.md).\n')
    print(markdown_table([p for p in PARAMETERS if p.experimental]), end='')
