"""The sensors and films a render onto which is possible, and what it needs.

``resolve`` refuses sensors records cannot be projected onto, ``views``
rebuilds a batch sensor's views (Mitsuba does not give them to Python),
``check_media`` refuses participating media, and ``check_memory`` refuses,
before anything runs, a film that cannot fit in the machine's memory.
"""

from __future__ import annotations

import os

import mitsuba as mi
import numpy as np

from . import develop


# Resident bytes per sample of a band while it renders, at its peak:
# measured 72-76 (Cornell box, sun-and-sky Sponza, 4 spp, with and without
# AOVs) and 134 (glossy Cornell box: radiance records' buffer and the camera
# rays the glossy lobes read) with benchmarks/memory.py; this is above both.
BYTES_PER_SAMPLE = 160
# ... and per direct-light ray where the film's filter is not a box (each
# ray is developed at its own position: its light, position and weight)
BYTES_PER_RAY = 32


def check_memory(sensor, spp, band_samples, names, alpha):
    """Refuse, before anything runs, a render that cannot fit in memory: a
    band's samples (BYTES_PER_SAMPLE each, and BYTES_PER_RAY per
    direct-light ray where the filter is not a box) and the film's pixels,
    held three times over (the developed image, the film's block, the
    result), against the machine's memory (LLVM backend; other backends
    are not checked)."""
    if not mi.variant().startswith('llvm'):
        return
    try:
        total = os.sysconf('SC_PAGE_SIZE') * os.sysconf('SC_PHYS_PAGES')
    except (ValueError, OSError, AttributeError):
        return
    film = sensor.film()
    w, h = [int(v) for v in film.crop_size()]
    spp = spp or sensor.sampler().sample_count()
    channels = sum(develop.width(n, alpha) for n in names) + 1     # (+ the weight)
    per_sample = BYTES_PER_SAMPLE
    if not film.rfilter().is_box_filter():
        per_sample += BYTES_PER_RAY * 8 * 2          # (up to 8 rays, and their refinement)
    need = min(w * h * spp, band_samples) * per_sample + 3 * w * h * channels * 4
    if need > 0.9 * total:
        raise MemoryError(
            f'radiance_cache_splat: a {w} x {h} render of {channels} channels needs about '
            f'{need / 2**30:.1f} GiB, more than this machine has ({total / 2**30:.1f} GiB): '
            'render fewer layers or a smaller film')



SENSORS = ('PerspectiveCamera', 'ThinLensCamera', 'OrthographicCamera', 'BatchSensor')


def views(sensor) -> list:
    """The sensors whose films make up ``sensor``'s: itself, or the views of
    a batch sensor of perspective cameras, rebuilt from its parameters
    (Mitsuba does not give its sub-sensors to Python), each with a film of
    its part of the batch film and the batch's filter and sampler."""
    if sensor.class_name() != 'BatchSensor':
        return [sensor]
    params = mi.traverse(sensor)
    keys = list(params.keys())
    prefixes = [k[:-len('.to_world')] for k in keys
                if k.endswith('.to_world') and k.count('.') == 1]
    width = [int(v) for v in sensor.film().size()]
    sizes = [[int(v) for v in params[f'{p}.film.size']] for p in prefixes]
    if not prefixes or any(f'{p}.x_fov' not in params for p in prefixes) \
            or sum(w for w, _ in sizes) != width[0]:
        raise NotImplementedError(
            'radiance_cache_splat: this batch sensor\'s views cannot be rebuilt (only batches '
            'of distinct perspective cameras can): render each view with its own sensor')
    views = []
    for p, (w, h) in zip(prefixes, sizes):
        matrix = np.array(params[f'{p}.to_world'].matrix)
        views.append(mi.load_dict({
            'type': 'perspective', 'fov_axis': 'x', 'fov': float(params[f'{p}.x_fov'][0]),
            'near_clip': float(params[f'{p}.near_clip']),
            'far_clip': float(params[f'{p}.far_clip']),
            'principal_point_offset_x': float(params[f'{p}.principal_point_offset_x'][0]),
            'principal_point_offset_y': float(params[f'{p}.principal_point_offset_y'][0]),
            'to_world': mi.ScalarTransform4f(matrix[..., 0] if matrix.ndim == 3 else matrix),
            'film': {'type': 'hdrfilm', 'width': w, 'height': h,
                     'rfilter': sensor.film().rfilter()},
            'sampler': sensor.sampler().clone()}))
    return views


def check_media(scene, shapes):
    """Participating media are refused with the reason: the records gather
    surface light only, and ``path``, the reference, ignores media too (the
    ground truth of a scene with media is ``volpath``)."""
    where = [s.id() or s.class_name() for s in shapes
             if s.interior_medium() is not None or s.exterior_medium() is not None]
    where += [f'sensor {s.id() or s.class_name()}' for s in scene.sensors()
              if s.get_medium() is not None]
    if where:
        raise NotImplementedError(
            'radiance_cache_splat: participating media are not supported (a medium on '
            f'{", ".join(where[:3])}{" ..." if len(where) > 3 else ""}): the records gather '
            "surface light only; render this scene with Mitsuba's volpath")


def film_alpha(film) -> bool:
    """Whether ``film`` has an alpha channel, the film refused with the
    reason where the splat cannot develop into it: a ``specfilm``'s
    channels are spectral bands, and the splat's light is RGB."""
    if film.class_name() != 'HDRFilm':
        raise NotImplementedError(
            f'radiance_cache_splat: a {film.class_name()} cannot be developed into (the '
            "records and the splat are RGB): use an 'hdrfilm' (any pixel_format)")
    return mi.has_flag(film.flags(), mi.FilmFlags.Alpha)


def sky_alpha(scene, hide_emitters: bool) -> bool:
    """Whether a camera ray that escapes counts as opaque in the alpha
    channel: as in Mitsuba's ``path``, where the scene has an environment
    emitter the ray sees (``hide_emitters`` off)."""
    return scene.environment() is not None and not hide_emitters


def resolve(scene, sensor):
    """The sensor ``sensor`` names (an index into the scene's, or itself),
    refused with the reason where records cannot be projected onto it."""
    if isinstance(sensor, int):
        sensors = scene.sensors()
        if not 0 <= sensor < len(sensors):
            raise IndexError(f'radiance_cache_splat: sensor index {sensor} out of range')
        sensor = sensors[sensor]
    if sensor.class_name() not in SENSORS:
        raise NotImplementedError(
            f'radiance_cache_splat: a {sensor.class_name()} cannot be splatted onto (records '
            f'are projected into the image): use one of {", ".join(SENSORS)}')
    return sensor
