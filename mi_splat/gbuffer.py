"""Step 1 of Algorithm 2: the G-buffer.

One entry per image sample (``spp`` jittered samples per pixel, so edges
anti-alias as in Mitsuba's own integrators), built by one coherent ray cast:
the data the splatting needs at every visible point (paper, Fig. 3).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from types import SimpleNamespace

import drjit as dr
import mitsuba as mi
import numpy as np

from . import jit
from .brdf import NONE
from .camera import Camera
from .soa import SoA
from .strata import APERTURE, PIXEL


@dataclass(frozen=True)
class SampleGrid:
    """The image samples of one render, laid out pixel-major.

    Sample ``i`` belongs to grid pixel ``i // spp``; grid pixel ``q`` is at
    ``(q % width, q // width)``.  ``origin`` is the absolute film position of
    grid pixel (0, 0): the crop offset, less the filter border when the film
    samples its border.
    """
    width: int
    height: int
    spp: int
    origin: tuple       # absolute film pixel of grid pixel (0, 0)
    crop_offset: tuple  # film crop window, for the sensor's sample space
    crop_size: tuple
    first: int = 0      # index of the grid's first sample in the whole film (bands)
    band: tuple = None  # (offset, size) of the pixels a band develops; None: the crop window

    @property
    def count(self) -> int:
        return self.width * self.height * self.spp

    @property
    def dev(self) -> SimpleNamespace:
        """The grid's numbers as kernel inputs (:func:`mi_splat.jit.values`):
        ``width``, ``height``, ``spp``, ``first`` (UInt32); ``ox``, ``oy``
        (``origin``), ``cx``, ``cy`` (``crop_offset``), ``sx``, ``sy`` (one
        over ``crop_size``) as Floats.  Kernels that read these are the same
        for every film size, crop window and spp.  (Made at each use: see
        :attr:`mi_splat.splat.Weighting.dev`.)"""
        u = jit.values(mi.UInt32, width=self.width, height=self.height, spp=self.spp,
                       first=self.first)
        f = jit.values(mi.Float, ox=self.origin[0], oy=self.origin[1], cx=self.crop_offset[0],
                       cy=self.crop_offset[1], sx=1.0 / self.crop_size[0],
                       sy=1.0 / self.crop_size[1])
        out = {k: v for k, v in {**vars(u), **vars(f)}.items() if not k.startswith('_')}
        for k in ('width', 'height', 'spp'):      # (divisors: 0 in padding lanes kills the process, SIGFPE)
            out[k] = dr.maximum(out[k], 1)
        # (and as exact multiply-high divisors: jit.Divisor)
        out['by_spp'], out['by_width'] = jit.Divisor(self.spp), jit.Divisor(self.width)
        return SimpleNamespace(**out)

    @staticmethod
    def of(film: mi.Film, spp: int) -> 'SampleGrid':
        size = [int(v) for v in film.crop_size()]
        origin = [int(v) for v in film.crop_offset()]
        crop_offset = tuple(origin)
        if film.sample_border():
            b = int(film.rfilter().border_size())
            size = [s + 2 * b for s in size]
            origin = [o - b for o in origin]
        count = size[0] * size[1] * spp
        if count > 2**32:
            raise ValueError(f'radiance_cache_splat: {count} samples exceed 2^32; '
                             'use fewer samples per pixel')
        return SampleGrid(size[0], size[1], spp, tuple(origin), crop_offset,
                          tuple(int(v) for v in film.crop_size()))

    @staticmethod
    def centres(film: mi.Film) -> 'SampleGrid':
        """One sample per pixel of the crop window, no filter border (for
        G-buffers at pixel centres)."""
        w, h = [int(v) for v in film.crop_size()]
        offset = tuple(int(v) for v in film.crop_offset())
        return SampleGrid(w, h, 1, offset, offset, (w, h))

    @property
    def window(self) -> tuple:
        """(offset, size) of the film pixels this grid develops."""
        return self.band if self.band is not None else (self.crop_offset, self.crop_size)

    def bands(self, max_samples: int) -> list:
        """The grid cut into horizontal bands of at most ``max_samples``
        samples (whole rows; one band where the film samples its filter's
        border, whose samples reach across bands)."""
        rows = max(1, max_samples // max(1, self.width * self.spp))
        if rows >= self.height or self.origin != self.crop_offset:
            return [self]
        out = []
        for y0 in range(0, self.height, rows):
            h = min(rows, self.height - y0)
            offset = (self.origin[0], self.origin[1] + y0)
            out.append(dataclasses.replace(self, height=h, origin=offset,
                                           first=self.first + y0 * self.width * self.spp,
                                           band=(offset, (self.width, h))))
        return out

    def pixel_of(self, index):
        """Grid pixel (x, y) of sample ``index``, as unsigned integers."""
        d = self.dev
        q = d.by_spp.div(index)
        y, x = d.by_width.divmod(q)
        return x, y


class GBuffer(SoA):
    """Per-sample surface data (struct of arrays).

    ``p``, ``n`` (shading normal) and ``ng`` (geometric normal), both turned
    towards the viewer; ``rho`` diffuse reflectance; ``hit`` whether the ray hit
    a surface; ``valid`` whether the point receives diffuse indirect light
    (a hit, facing a reflecting side, with non-zero diffuse reflectance);
    ``footprint`` the world-space size of one pixel on the surface at the
    hit, as the radius bounds read it (:func:`pixel_footprint`);
    ``pos`` the film position at which the sample is accumulated (a *lean*
    G-buffer, :func:`build`, has ``ng`` only as ``ng_oct``, its octahedral
    code, and no ``footprint``, nor, with a box filter, ``pos``: 43 bytes
    per sample); ``o``,
    ``d`` the camera ray (``None`` unless asked for: only glossy and traced
    lobes read them: 24 bytes per sample more);
    ``weight`` the sensor's sampling
    weight (a literal, no memory, where it is the same for every sample); ``mat``
    the glossy material whose lobe radiance records serve
    (:mod:`mi_splat.brdf`; ``NONE`` elsewhere); ``traced`` whether the
    sample's non-diffuse lobes (specular, transmission, glossy lobes the
    cache cannot serve) are traced; ``whole`` whether its BSDF is traced
    whole (a BSDF whose diffuse part cannot be told apart: no records).
    """

    FIELDS = ('p', 'n', 'ng', 'ng_oct', 'rho', 'hit', 'valid', 'footprint', 'pos',
              'o', 'd', 'weight', 'mat', 'traced', 'whole')

    def positions(self, grid: SampleGrid) -> mi.Point2f:
        """Where the samples are accumulated on the film: ``pos``, or their
        pixels where a lean G-buffer has none (a box filter)."""
        return pixel_positions(grid) if self.pos is None else self.pos

    def keep(self, *names) -> 'GBuffer':
        """The G-buffer with only the fields ``names`` (the others ``None``,
        their memory freed once nothing else holds them)."""
        return GBuffer(**{f: getattr(self, f) if f in names else None for f in self.FIELDS})


def camera_rays(sensor: mi.Sensor, grid: SampleGrid, strata=None, sampler=None,
                centered: bool = False, per_sample: int = 1, index=None):
    """Camera rays of the samples of ``grid``, ``per_sample`` rays each
    (lane ``i * per_sample + j`` is ray ``j`` of sample ``i``); with
    ``index``, of those samples only (one ray each; ``strata`` made over
    the same samples, :func:`mi_splat.pipeline.strata`), the same rays.

    With ``centered`` every ray leaves its pixel centre; otherwise ``strata``
    (:class:`mi_splat.strata.PixelStrata` over ``spp * per_sample`` points
    per pixel) places it, stratified over the pixel with its siblings, so
    that edges anti-alias faster than 1/N; without ``strata``, ``sampler``
    jitters it.  Returns the ray differentials, the sensor's sampling
    weights and the film positions at which the samples are accumulated
    (the pixel itself with a box filter, as Mitsuba does)."""
    if index is not None and (strata is None or per_sample != 1) and not centered:
        raise ValueError('camera_rays: a subset of samples needs their strata, one ray each')
    film = sensor.film()
    lane = dr.arange(mi.UInt32, grid.count * per_sample) if index is None else index
    pixel = pixel_positions(grid, lane // per_sample if per_sample > 1 else lane)
    if centered:
        offset = mi.Vector2f(0.5)
    elif strata is not None:
        offset = mi.Vector2f(*strata.point(0, 1, PIXEL, 2))
    else:
        offset = sampler.next_2d()
    pos_f = pixel + offset

    # Sensor sample space spans the crop window (as in Mitsuba's sample_rays)
    d = grid.dev
    sample2 = mi.Point2f((pos_f.x - d.cx) * d.sx, (pos_f.y - d.cy) * d.sy)
    aperture = mi.Point2f(0.5)
    if sensor.needs_aperture_sample() and not centered:
        aperture = mi.Point2f(*strata.point(0, 1, APERTURE, 2)) if strata is not None \
            else sampler.next_2d()
    ray, weight = Camera.of(sensor).rays(sample2, aperture)
    pos = pixel if film.rfilter().is_box_filter() else pos_f
    return ray, weight, pos


def record_points(gb: GBuffer, ray: mi.RayDifferential3f, index):
    """The record points ``(p, n, ng, footprint)`` of samples ``index`` of a
    lean G-buffer (:func:`build`), whose camera rays are ``ray``
    (:func:`camera_rays` with ``index``): the normal from its octahedral
    code, the footprint from the ray's differentials at the point's depth."""
    p = dr.gather(mi.Point3f, gb.p, index)
    ng = from_octahedral(dr.gather(mi.UInt32, gb.ng_oct, index))
    return (p, dr.gather(mi.Vector3f, gb.n, index), ng,
            pixel_footprint(ray, dr.dot(p - ray.o, ray.d), ng))


def octahedral(v: mi.Vector3f) -> mi.UInt32:
    """A unit vector in 32 bits: its octahedral map (Cigolle et al. 2014,
    "A survey of efficient representations for independent unit vectors"),
    16 bits per coordinate, within 1e-4 radians."""
    a = v / (dr.abs(v.x) + dr.abs(v.y) + dr.abs(v.z))
    sx, sy = dr.select(a.x >= 0, 1.0, -1.0), dr.select(a.y >= 0, 1.0, -1.0)
    x = dr.select(a.z >= 0, a.x, (1.0 - dr.abs(a.y)) * sx)
    y = dr.select(a.z >= 0, a.y, (1.0 - dr.abs(a.x)) * sy)
    qx = mi.UInt32(dr.round(dr.clip(x * 0.5 + 0.5, 0.0, 1.0) * 65535.0))
    qy = mi.UInt32(dr.round(dr.clip(y * 0.5 + 0.5, 0.0, 1.0) * 65535.0))
    return qx | (qy << 16)


def from_octahedral(code: mi.UInt32) -> mi.Vector3f:
    """The unit vector of an :func:`octahedral` code."""
    x = mi.Float(code & 0xFFFF) * (2.0 / 65535.0) - 1.0
    y = mi.Float(code >> 16) * (2.0 / 65535.0) - 1.0
    z = 1.0 - dr.abs(x) - dr.abs(y)
    sx, sy = dr.select(x >= 0, 1.0, -1.0), dr.select(y >= 0, 1.0, -1.0)
    x, y = dr.select(z >= 0, x, (1.0 - dr.abs(y)) * sx), dr.select(z >= 0, y, (1.0 - dr.abs(x)) * sy)
    return dr.normalize(mi.Vector3f(x, y, z))


# The smallest cosine of the view angle at which the radius bounds follow
# the surface's foreshortening (60 degrees; docs/measurements.md, "Bounds
# on the projected disc")
GRAZING_COS = 0.5


def pixel_footprint(ray: mi.RayDifferential3f, t, ng) -> mi.Float:
    """The world-space size on the surface of one pixel, as the radius
    bounds read it, at depth ``t`` along ``ray`` on a surface of normal
    ``ng``: the mean distance between the ray and its one-pixel
    differentials there, over the cosine of the view angle (at least
    :data:`GRAZING_COS`).  A record's disc of radius R on a surface seen at
    angle theta projects to an ellipse whose minor axis is R cos(theta):
    with this footprint the screen-space minimum (``min_radius`` pixels,
    Tabellion and Lamorlette 2004) holds along that axis too, instead of
    leaving records seen at an angle slivers a pixel wide, each covering
    few samples, as many records as a silhouette has pixels."""
    p = ray.o + t * ray.d
    fx = dr.norm(ray.o_x + t * ray.d_x - p)
    fy = dr.norm(ray.o_y + t * ray.d_y - p)
    return foreshortened(0.5 * (fx + fy), ng, ray.d)


def foreshortened(size, ng, d, inverse: bool = False) -> mi.Float:
    """``size`` over the cosine between ``ng`` and the view direction ``d``
    (at least :data:`GRAZING_COS`); times it with ``inverse``."""
    cos = dr.maximum(dr.abs(dr.dot(ng, d)), GRAZING_COS)
    return mi.Float(size * cos if inverse else size / cos)


def pixel_positions(grid: SampleGrid, index=None) -> mi.Point2f:
    """The film pixel (its corner) of samples ``index`` of ``grid`` (all by
    default): where a box filter accumulates them."""
    if index is None:
        index = dr.arange(mi.UInt32, grid.count)
    x, y = grid.pixel_of(index)
    return mi.Point2f(mi.Float(x) + grid.dev.ox, mi.Float(y) + grid.dev.oy)


ALBEDO_NODES = 8    # Gauss-Legendre nodes in cos(theta) of the diffuse albedo estimate
ALBEDO_AZIMUTHS = 2


def _albedo_quadrature():
    """Outgoing directions (local, z up) and weights that integrate a
    function of the outgoing direction against cos(theta) / pi over the
    hemisphere: Gauss-Legendre in cos(theta) (the integrand is smooth in it,
    Fresnel factors included), uniform in azimuth."""
    x, w = np.polynomial.legendre.leggauss(ALBEDO_NODES)
    c, w = 0.5 * (x + 1.0), 0.5 * w                  # nodes in cos(theta) on [0, 1]
    out = []
    for ci, wi in zip(c, w):
        si = float(np.sqrt(max(0.0, 1.0 - ci * ci)))
        for k in range(ALBEDO_AZIMUTHS):
            phi = 2.0 * np.pi * (k + 0.25) / ALBEDO_AZIMUTHS
            # int g cos / pi dw = int_0^1 2 c g dc (uniform azimuth)
            out.append(((float(si * np.cos(phi)), float(si * np.sin(phi)), float(ci)),
                        float(2.0 * ci * wi / ALBEDO_AZIMUTHS)))
    return out


def diffuse_reflectance(si: mi.SurfaceInteraction3f, bsdf, active=True) -> mi.Color3f:
    """The directional albedo of the BSDF's *diffuse lobe* at ``si``: the
    reflectance ``rho`` with which irradiance records give outgoing radiance
    ``rho / pi E`` (Eq. 6), exact under uniform incident light.

    Only the diffuse reflection lobe is enabled (``BSDF.eval_diffuse_
    reflectance`` falls back to pi f(w_i, n) of the whole BSDF where a plugin
    does not define it: a rough conductor would get a diffuse term it does
    not have, a blend or a mask the whole of their diffuse child), and its
    cosine-weighted integral over the outgoing directions on the viewer's
    side is taken by a fixed quadrature (:func:`_albedo_quadrature`, 16
    evaluations): exact for a Lambertian lobe, within 0.1% for ``plastic``'s
    Fresnel-weighted one (pi f(w_i, n) alone is 5% too bright there, and
    ``plastic``'s ``eval_diffuse_reflectance`` 4%)."""
    ctx = mi.BSDFContext(mi.TransportMode.Radiance, mi.BSDFFlags.DiffuseReflection)
    side = dr.select(mi.Frame3f.cos_theta(si.wi) >= 0, 1.0, -1.0)
    rho = mi.Color3f(0.0)
    for (x, y, z), weight in _albedo_quadrature():
        # (Mitsuba's eval includes the cosine: eval / cos integrates f cos)
        wo = mi.Vector3f(x, y, z * side)
        rho += mi.Color3f(bsdf.eval(ctx, si, wo, active)) * (dr.pi * weight / z)
    return rho


def record_surface(si: mi.SurfaceInteraction3f, bsdf, active):
    """What irradiance records need of a surface hit: the diffuse albedo
    ``rho`` of its diffuse lobe (zero where not ``active``), whether it
    receives records, and its shading normal turned towards the viewer."""
    rho = dr.select(active, diffuse_reflectance(si, bsdf, active), 0.0)
    front = mi.Frame3f.cos_theta(si.wi) > 0
    n = mi.Vector3f(dr.select(front, si.sh_frame.n, -si.sh_frame.n))
    return mi.Color3f(rho), receives_records(si, bsdf, rho), n


def receives_records(si: mi.SurfaceInteraction3f, bsdf, rho) -> mi.Bool:
    """Whether a camera ray's hit gets irradiance records: a surface whose
    side facing the ray reflects diffusely."""
    front = mi.Frame3f.cos_theta(si.wi) > 0
    two_sided = mi.has_flag(bsdf.flags(), mi.BSDFFlags.BackSide)
    return si.is_valid() & (dr.max(rho) > 0) & (front | two_sided)


def build(scene: mi.Scene, sensor: mi.Sensor, sampler: mi.Sampler, grid: SampleGrid,
          centered: bool = False, materials=None, strata=None,
          rays: bool | None = None, lean: bool = False, evaluate: bool = True) -> GBuffer:
    """Cast one camera ray per sample of ``grid`` and record what it hits.

    Samples are placed as :func:`camera_rays` says (``centered`` for
    ``RadianceCacheSplatIntegrator.splat``).  ``materials``
    (:class:`mi_splat.brdf.GlossyMaterials`) marks glossy samples; without
    it no sample is glossy, and the material index is a literal.  ``rays``
    keeps the camera rays (``o``, ``d``); by default only with glossy
    materials, whose lobes read them.  ``lean`` keeps what only record
    points read in less (``ng`` as its 32-bit octahedral code ``ng_oct``,
    no ``footprint``: :func:`record_points` finds it at the picks), and,
    with a box filter, no film positions (:func:`pixel_positions` gives
    them): 20 bytes per sample fewer while placement runs.
    """
    ray, weight, pos = camera_rays(sensor, grid, strata, sampler, centered)
    si = scene.ray_intersect(ray, ray_flags=mi.RayFlags.All, coherent=True)
    bsdf = si.bsdf(ray)
    hit = si.is_valid()

    front = mi.Frame3f.cos_theta(si.wi) > 0
    glossy = materials is not None and bool(materials.materials)
    if glossy:
        mat, traced, whole = materials.lookup(bsdf, hit)
        mat = mi.UInt32(dr.select(front & hit, mat, NONE))   # records serve the facing side
    else:
        mat = dr.full(mi.UInt32, NONE, dr.width(hit))      # (a literal: no memory)
        traced, whole = mi.Bool(False), mi.Bool(False)
    rays = glossy if rays is None else rays
    rho, valid, n = record_surface(si, bsdf, hit & ~whole)
    ng = dr.select(dr.dot(si.n, ray.d) < 0, si.n, -si.n)
    footprint = pixel_footprint(ray, dr.select(hit, si.t, 0.0), ng)

    box = sensor.film().rfilter().is_box_filter()
    gb = GBuffer(p=mi.Point3f(dr.select(hit, si.p, 0.0)), n=mi.Vector3f(n),
                   ng=None if lean else mi.Vector3f(ng),
                   ng_oct=octahedral(ng) if lean else None, rho=mi.Color3f(rho),
                   hit=hit, valid=valid, footprint=None if lean else footprint,
                   pos=None if lean and box else pos,
                   o=mi.Point3f(ray.o) if rays else None,
                   d=mi.Vector3f(ray.d) if rays else None,
                   weight=mi.Color3f(weight), mat=mat,
                   traced=hit & traced, whole=hit & whole)
    return gb.eval() if evaluate else gb
