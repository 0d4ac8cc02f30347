"""Reading EXR files channel by channel (the OpenEXR package: Mitsuba's
``Bitmap`` reads a multichannel EXR as one interleaved array, without its
channel names in NumPy form), reading and writing RGB EXR files (the same package:
Mitsuba 3.9's ``Bitmap.write`` of an EXR never returns in a process whose
Dr.Jit thread count was set to 1, as on a one-core cluster worker),
tonemapped PNG, video.  Multichannel EXRs are written by Mitsuba itself:
``film.bitmap().write(path)``."""

from __future__ import annotations

import pathlib

import numpy as np


def read_exr(path) -> dict:
    """Channels of an EXR file as a dict of (H, W) float arrays."""
    import OpenEXR

    with OpenEXR.File(str(path), separate_channels=True) as f:
        return {name: np.array(ch.pixels) for name, ch in f.channels().items()}


def read_exr_rgb(path) -> np.ndarray:
    """An RGB EXR file (as :func:`write_exr` or Mitsuba writes it) as an
    (H, W, 3) float32 array."""
    import OpenEXR

    with OpenEXR.File(str(path)) as f:
        channels = f.channels()
        if 'RGB' not in channels:
            raise ValueError(f'{path}: no R, G, B channels (found {sorted(channels)})')
        return np.array(channels['RGB'].pixels, dtype=np.float32)


def write_exr(path, rgb):
    """Write an (H, W, 3) float image as a float32 RGB EXR (ZIP compressed)."""
    import OpenEXR

    pathlib.Path(path).parent.mkdir(parents=True, exist_ok=True)
    header = {'compression': OpenEXR.ZIP_COMPRESSION, 'type': OpenEXR.scanlineimage}
    img = np.ascontiguousarray(np.asarray(rgb, dtype=np.float32)[..., :3])
    with OpenEXR.File(header, {'RGB': img}) as f:
        f.write(str(path))


def _srgb8_bitmap(rgb):
    import mitsuba as mi

    img = np.clip(np.nan_to_num(np.asarray(rgb, dtype=np.float32)), 0, None)
    bmp = mi.Bitmap(np.ascontiguousarray(img), pixel_format=mi.Bitmap.PixelFormat.RGB)
    return bmp.convert(mi.Bitmap.PixelFormat.RGB, mi.Struct.Type.UInt8, srgb_gamma=True)


def to_srgb8(rgb) -> np.ndarray:
    """Tonemap linear RGB (clamp, sRGB curve) to an (H, W, 3) uint8 array."""
    return np.array(_srgb8_bitmap(rgb))


def write_png(path, rgb):
    """Tonemap linear RGB (clamp, sRGB curve) and write an 8-bit PNG."""
    pathlib.Path(path).parent.mkdir(parents=True, exist_ok=True)
    _srgb8_bitmap(rgb).write(str(path))


def write_video(path, frames, fps: float) -> pathlib.Path:
    """Write uint8 (H, W, 3) frames as a video through imageio's ffmpeg plugin
    (``imageio-ffmpeg``); where ffmpeg is unavailable, as an animated GIF
    beside ``path``.  Returns the file written."""
    import imageio.v2 as imageio

    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() != '.gif':
        try:
            import imageio_ffmpeg  # noqa: F401
            # macro_block_size=1: any frame size (no rescaling to multiples of 16)
            with imageio.get_writer(str(path), fps=fps, codec='libx264', quality=8,
                                    macro_block_size=1, pixelformat='yuv420p'
                                    if all(s % 2 == 0 for s in frames[0].shape[:2]) else None) as w:
                for f in frames:
                    w.append_data(f)
            return path
        except (ImportError, RuntimeError, OSError):
            path = path.with_suffix('.gif')
    imageio.mimsave(str(path), list(frames), duration=1000.0 / fps, loop=0)
    return path
