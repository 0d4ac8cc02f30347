"""Film development: per-sample layers to normalised images, and to the film.

:data:`LAYERS` is the one list of the layers a render makes (name, channel
count); :class:`Output` develops any of them, band by band, into one image
laid out as the film's own block (its RGB(A) channels, the weight channel,
then the AOVs), which :func:`to_film` hands to the film so that
``film.bitmap()`` holds it (and ``Bitmap.write`` writes it);
:func:`channel_names` names the channels as Mitsuba's AOVs are named.

The samples of the G-buffer and the direct-light stage's own camera rays
(``direct_supersampling``) are developed with the film's reconstruction
filter, each set normalised by its own filter weights, and added: a pixel is
the filtered mean of the cached light over the G-buffer's samples plus the
filtered mean of the direct light over its rays.  With a box filter every
sample and ray lies in its own pixel: a pixel is the mean of its samples
plus the mean of its direct-light rays (already one value per pixel,
:class:`mi_splat.direct.ImageDirect`), summed straight into the output by
the kernel that composes the samples (no image block, no per-sample layer
in memory).
"""

from __future__ import annotations

import drjit as dr
import mitsuba as mi
import numpy as np

from . import jit

# name: channels.  'rgb' the image; 'direct' the visible emission and direct
# light; 'indirect' the cached bounce (diffuse and glossy); 'glossy' its
# glossy part (radiance records and traced lobes); 'irradiance' the
# normalised irradiance splat buffer; 'weight' the sum of record weights;
# 'records' record centres projected to pixels, counted (per pixel, not
# developed from samples); 'albedo' and 'normal' the G-buffer's diffuse
# reflectance and shading normal (the denoiser's guides, mi_splat.denoiser).
LAYERS = {'rgb': 3, 'direct': 3, 'indirect': 3, 'glossy': 3, 'irradiance': 3,
          'weight': 1, 'records': 1, 'albedo': 3, 'normal': 3}
RAY_LAYERS = ('rgb', 'direct')   # the layers the direct light's own rays add to


def width(name: str, alpha: bool = False) -> int:
    """Channels layer ``name`` takes in a developed image (``rgb`` one more
    with the film's alpha)."""
    return LAYERS[name] + (1 if name == 'rgb' and alpha else 0)


def offsets(names, alpha: bool = False) -> dict:
    """The channel of each layer's first component in an output of the
    layers ``names`` (:class:`Output`: the film's weight channel after the
    RGB(A) channels)."""
    at, c = {}, 0
    for n in names:
        at[n] = c + (1 if c >= (4 if alpha else 3) else 0)
        c += width(n, alpha)
    return at


def channel_names(name: str) -> list:
    """The channels of layer ``name``: ``<name>.R/G/B``, or ``<name>``."""
    return [f'{name}.{c}' for c in 'RGB'] if LAYERS[name] == 3 else [name]


class Output:
    """The developed image of one render, (H, W, C + 1) over the film's
    crop window: the layers ``names`` (``rgb`` first; ``records`` is filled
    in by :meth:`put_records`), ``rgb`` with the film's alpha channel when
    ``alpha`` (1 where the camera ray hits a surface, and everywhere where
    ``sky``: the escaping rays see an environment, as Mitsuba's ``path``
    counts them), and the film's weight channel (1) after the RGB(A)
    channels, where Mitsuba's film block has it.  Bands develop into their
    rows."""

    def __init__(self, film: mi.Film, names, alpha: bool = False, sky: bool = False):
        self.film, self.names, self.alpha, self.sky = film, tuple(names), alpha, sky
        self.w, self.h = [int(v) for v in film.crop_size()]
        self.base = 4 if alpha else 3
        self.C = sum(width(n, alpha) for n in self.names) + 1
        self.data = dr.zeros(mi.Float, self.w * self.h * self.C)
        self.at = offsets(self.names, alpha)

    def channels(self, layers: dict, gb) -> list:
        """(output channel, value) of every per-sample channel of ``layers``."""
        out = []
        for name in self.names:
            if name == 'records':
                continue
            v = layers[name]
            parts = [v.x, v.y, v.z] if LAYERS[name] == 3 else [v]
            out += [(self.at[name] + i, p) for i, p in enumerate(parts)]
            if name == 'rgb' and self.alpha:
                out.append((3, mi.Float(1.0) if self.sky else dr.select(gb.hit, 1.0, 0.0)))
        return out

    def put_band(self, grid, gb, layers: dict, direct):
        """Develop one band's per-sample ``layers`` and its ``direct`` light
        (:class:`mi_splat.direct.ImageDirect`: per pixel or per ray; the
        per-sample form is already in ``layers``) into its rows."""
        (ox, oy), (bw, bh) = grid.window
        row0 = oy - int(self.film.crop_offset()[1])
        v = jit.values(mi.UInt32, row0=row0, C=self.C, base=self.base, width=self.w)
        box = self.film.rfilter().is_box_filter() and (grid.width, grid.height) == (bw, bh)
        channels = self.channels(layers, gb)
        if box:
            self._put_box(grid, channels, direct, v)
        else:
            image = self._block_mean(grid, gb.positions(grid), [val for _, val in channels])
            if direct.rays is not None:
                L, pos, weight = direct.rays
                rays = [self._ray_channel(c, L) for c, _ in channels]
                image += self._block_mean(grid, pos, rays, weight)
            self._put_image(image, [c for c, _ in channels], v)

    def _ray_channel(self, c, L):
        for n in RAY_LAYERS:
            if n in self.at and self.at[n] <= c < self.at[n] + 3:
                return L[c - self.at[n]]
        return mi.Float(0.0)

    def _put_box(self, grid, channels, direct, v):
        """Box filter: each sample adds its channels over spp to its pixel
        (atomics, reduced within SIMD packets first), the weight channel
        and the pixel's direct light once per pixel; one kernel."""
        d = grid.dev
        i = dr.arange(mi.UInt32, grid.count)
        pixel, s = d.by_spp.divmod(i)
        first = s == 0
        x, y = grid.pixel_of(i)
        out = ((y + v.row0) * v.width + x) * v.C
        inv = dr.rcp(mi.Float(d.spp))
        for c, val in channels:
            dr.scatter_reduce(dr.ReduceOp.Add, self.data, val * inv, out + c,
                              mode=dr.ReduceMode.Local)
        dr.scatter(self.data, 1.0, out + v.base, first)
        if direct.pixel is not None:
            Ld = dr.gather(mi.Color3f, direct.pixel, pixel, first)
            for n in RAY_LAYERS:
                if n in self.at:
                    for k in range(3):
                        dr.scatter_reduce(dr.ReduceOp.Add, self.data, Ld[k],
                                          out + self.at[n] + k, first,
                                          mode=dr.ReduceMode.Local)
        dr.eval(self.data)

    def _block_mean(self, grid, pos, channels, weight=None) -> mi.TensorXf:
        """``channels`` accumulated at ``pos`` with the film's filter and
        divided by the filter weights: an (h, w, C) tensor of the grid's
        window.  With ``weight``, each entry's filter weight is scaled by it
        (entries that sample a region more densely weigh less)."""
        offset, size = grid.window
        block = mi.ImageBlock(mi.ScalarVector2u(size), mi.ScalarPoint2i(offset),
                              len(channels) + 1, self.film.rfilter())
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

    def _put_image(self, image, at, v):
        """An (h, w, len(at)) normalised image into rows of the output."""
        h, w = image.shape[0], image.shape[1]
        q = dr.arange(mi.UInt32, h * w)
        out = (q + v.row0 * v.width) * v.C
        for j, c in enumerate(at):
            dr.scatter(self.data, image[..., j].array, out + c)
        dr.scatter(self.data, 1.0, out + v.base)
        dr.eval(self.data)

    def put_records(self, records: np.ndarray):
        """The per-pixel ``records`` image (H, W, 1) into its channel."""
        data = np.array(self.data).reshape(self.h, self.w, self.C)
        data[..., self.at['records']] = records[..., 0]
        self.data = mi.Float(data.ravel())

    def tensor(self) -> mi.TensorXf:
        """The (H, W, C + 1) image, the weight channel included."""
        return mi.TensorXf(self.data, shape=(self.h, self.w, self.C))


def split_layers(image, names, alpha: bool = False) -> dict:
    """NumPy (H, W, C) images per layer of an image of the layers ``names``
    (:meth:`Output.tensor` without its weight channel)."""
    img, out, c = np.array(image).reshape(image.shape), {}, 0
    for name in names:
        out[name] = img[..., c:c + LAYERS[name]]
        c += width(name, alpha)
    return out


def to_film(film: mi.Film, data: list) -> mi.TensorXf:
    """Put an (H, W, C + 1) output (:meth:`Output.tensor`: the film's own
    channels, its weight channel, the AOVs), the one entry of the list
    ``data``, into ``film`` and develop it, so that ``film.bitmap()`` holds
    it; the developed image, evaluated.  The output is dropped once the film
    holds it (taken out of ``data``), before the developed image is made:
    three images at once, not four (a 20000^2 render peaked at 17 GB)."""
    block = mi.ImageBlock(tensor=data.pop(), offset=film.crop_offset(), rfilter=film.rfilter())
    film.put_block(block)
    del block
    image = film.develop()
    dr.eval(image)
    return image
