"""Film development: per-sample values to a normalised (H, W, C) image.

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


def _block_mean(film: mi.Film, pos: mi.Point2f, channels: list) -> mi.TensorXf:
    """``channels`` accumulated at ``pos`` with the film's filter and divided
    by the filter weights: an (H, W, C) tensor."""
    block = mi.ImageBlock(film.crop_size(), film.crop_offset(), len(channels) + 1,
                          film.rfilter())
    block.put(pos, channels + [mi.Float(1.0)])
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
    ``rays = (ray_channels, ray_pos)``: values along separate camera rays
    (the same C channels), developed on their own weights and added."""
    w, h = [int(v) for v in film.crop_size()]
    box = film.rfilter().is_box_filter() and (grid.width, grid.height) == (w, h)
    if box and rays is None:
        return _pixel_mean(grid, channels)
    image = _block_mean(film, pos, channels)
    if rays is not None:
        image += _block_mean(film, rays[1], rays[0])
    return image


def to_film(film: mi.Film, image: mi.TensorXf) -> mi.TensorXf:
    """Put a normalised (H, W, C) image (C: the film's channels without the
    weight) into ``film`` and develop it, so that ``film.bitmap()`` holds it."""
    h, w, C = image.shape
    ones = dr.full(mi.Float, 1.0, h * w)
    data = mi.TensorXf(dr.ravel(mi.ArrayXf([image[..., c].array for c in range(C)] + [ones])),
                       shape=(h, w, C + 1))
    film.put_block(mi.ImageBlock(tensor=data, offset=film.crop_offset(), rfilter=film.rfilter()))
    return film.develop()
