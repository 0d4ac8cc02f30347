"""Film development: per-sample layers to normalised images, and to the film.

:data:`LAYERS` is the one list of the layers a render makes (name, channel
count); :func:`develop_layers` develops any of them in one pass,
:func:`channel_names` names their channels as Mitsuba's AOVs are named, and
:func:`to_film` puts the result into the film so that ``film.bitmap()``
holds it (and ``Bitmap.write`` writes it).

The samples of the G-buffer and the direct-light stage's own camera rays
(``direct_supersampling``) are developed with the film's reconstruction
filter, each set normalised by its own filter weights, and added: a pixel is
the filtered mean of the cached light over the G-buffer's samples plus the
filtered mean of the direct light over its rays.  With a box filter every
sample and ray lies in its own pixel, and the mean of a pixel's samples
needs no image block (sample order is pixel-major).
"""

from __future__ import annotations

import drjit as dr
import mitsuba as mi
import numpy as np

# name: channels.  'rgb' the image; 'direct' the visible emission and direct
# light; 'indirect' the cached bounce (diffuse and glossy); 'glossy' its
# glossy part (radiance records and traced lobes); 'irradiance' the
# normalised irradiance splat buffer; 'weight' the sum of record weights;
# 'records' record centres projected to pixels, counted (per pixel, not
# developed from samples).
LAYERS = {'rgb': 3, 'direct': 3, 'indirect': 3, 'glossy': 3, 'irradiance': 3,
          'weight': 1, 'records': 1}
RAY_LAYERS = ('rgb', 'direct')   # the layers the direct light's own rays add to


def width(name: str, alpha: bool = False) -> int:
    """Channels layer ``name`` takes in a developed image (``rgb`` one more
    with the film's alpha)."""
    return LAYERS[name] + (1 if name == 'rgb' and alpha else 0)


def channel_names(name: str) -> list:
    """The channels of layer ``name``: ``<name>.R/G/B``, or ``<name>``."""
    return [f'{name}.{c}' for c in 'RGB'] if LAYERS[name] == 3 else [name]


def _block_mean(film: mi.Film, grid, pos: mi.Point2f, channels: list,
                weight=None) -> mi.TensorXf:
    """``channels`` accumulated at ``pos`` with the film's filter and divided
    by the filter weights: an (H, W, C) tensor of the grid's window.  With
    ``weight``, each entry's filter weight is scaled by it (entries that
    sample a region more densely weigh less)."""
    offset, size = grid.window
    block = mi.ImageBlock(mi.ScalarVector2u(size), mi.ScalarPoint2i(offset), len(channels) + 1,
                          film.rfilter())
    if weight is None:
        block.put(pos, channels + [mi.Float(1.0)])
    else:
        block.put(pos, [c * weight for c in channels] + [mi.Float(weight)])
    t = block.tensor()
    C = len(channels)
    w = t[..., C]
    inv = dr.select(w > 0, dr.rcp(w), 0.0)
    return mi.TensorXf(dr.ravel(mi.ArrayXf([t[..., c].array * inv.array for c in range(C)])),
                       shape=(t.shape[0], t.shape[1], C))


def _pixel_mean(grid, channels: list) -> mi.TensorXf:
    """Box filter, one sample grid per film: the mean of each pixel's samples."""
    means = [dr.block_sum(c, grid.spp) / grid.spp if grid.spp > 1 else mi.Float(c)
             for c in channels]
    return mi.TensorXf(dr.ravel(mi.ArrayXf(means)),
                       shape=(grid.height, grid.width, len(channels)))


def develop_image(film: mi.Film, grid, pos: mi.Point2f, channels: list,
                  rays=None) -> mi.TensorXf:
    """The normalised (H, W, C) image of per-sample ``channels`` (Floats, one
    entry per sample of ``grid``, accumulated at ``pos``), plus, when given,
    ``rays = (ray_channels, ray_pos, ray_weight)``: values along separate
    camera rays (the same C channels), developed on their own weights (times
    ``ray_weight`` where not None) and added."""
    w, h = grid.window[1]
    box = film.rfilter().is_box_filter() and (grid.width, grid.height) == (w, h)
    if box and rays is None:
        return _pixel_mean(grid, channels)
    image = _block_mean(film, grid, pos, channels)
    if rays is not None:
        image += _block_mean(film, grid, rays[1], rays[0], rays[2])
    return image


def develop_layers(film: mi.Film, grid, gb, layers: dict, names, alpha: bool = False):
    """The per-sample layers ``names`` (in that order; see :data:`LAYERS`;
    not ``records``) of one render's ``layers`` as one normalised (H, W, C)
    image of the grid's window, with the film's filter; ``alpha`` adds the
    alpha channel after ``rgb``."""
    rays = layers.get('direct_rays')
    channels, ray_channels = [], []
    for name in names:
        v = layers[name]
        parts = [v.x, v.y, v.z] if LAYERS[name] == 3 else [v]
        channels += parts
        if rays is not None:
            Ld = rays[0]
            ray_channels += [Ld.x, Ld.y, Ld.z] if name in RAY_LAYERS else \
                [mi.Float(0.0)] * len(parts)
        if name == 'rgb' and alpha:
            channels.append(dr.select(gb.hit, 1.0, 0.0))
            ray_channels += [mi.Float(0.0)] if rays is not None else []
    return develop_image(film, grid, gb.positions(grid), channels,
                         (ray_channels,) + tuple(rays[1:]) if rays is not None else None)


def with_records(image, names, alpha: bool, records: np.ndarray) -> mi.TensorXf:
    """``image`` (developed from ``names`` without ``records``) with the
    per-pixel ``records`` image (H, W, 1) put in its place among ``names``."""
    at = list(names).index('records')
    c = sum(width(n, alpha) for n in names[:at])
    img = np.array(image).reshape(image.shape)
    return mi.TensorXf(np.concatenate([img[..., :c], records, img[..., c:]], -1))


def split_layers(image, names, alpha: bool = False) -> dict:
    """NumPy (H, W, C) images per layer of an image made by
    :func:`develop_layers`."""
    img, out, c = np.array(image).reshape(image.shape), {}, 0
    for name in names:
        out[name] = img[..., c:c + LAYERS[name]]
        c += width(name, alpha)
    return out


def to_film(film: mi.Film, image: mi.TensorXf, base: int) -> mi.TensorXf:
    """Put a normalised (H, W, C) image into ``film`` and develop it, so that
    ``film.bitmap()`` holds it: its first ``base`` channels are the film's
    own (RGB or RGBA), the rest its AOVs (``film.prepare``'s names); the
    film's weight channel goes between them."""
    h, w, C = image.shape
    ones = dr.full(mi.Float, 1.0, h * w)
    cols = [image[..., c].array for c in range(C)]
    data = mi.TensorXf(dr.ravel(mi.ArrayXf(cols[:base] + [ones] + cols[base:])),
                       shape=(h, w, C + 1))
    film.put_block(mi.ImageBlock(tensor=data, offset=film.crop_offset(), rfilter=film.rfilter()))
    return film.develop()
