"""The splat's image denoised by Intel Open Image Denoise (the ``denoise``
parameter).

The splat's remaining noise is per-pixel Monte Carlo: its direct light and
traced lobes (the cached light is smooth).  Its G-buffer already holds what
OIDN asks for as guides, noise-free: each sample's diffuse reflectance and
shading normal, developed like the image (the ``albedo`` and ``normal``
layers), where ``path`` + OIDN has to render them.  :func:`denoise_image`
filters the developed RGB with them (CPU, ``hdr=True``, quality ``high``),
on the host: one read of the image, one write.  ``pyoidn`` is an optional
extra (``pip install mi_splat[denoise]``); asked for without it, the plugin
refuses at load (:func:`require`).
"""

from __future__ import annotations

import numpy as np

GUIDES = ('albedo', 'normal')
MISSING = ("radiance_cache_splat: 'denoise' needs Intel Open Image Denoise: "
           "pip install 'mi_splat[denoise]' (the pyoidn package)")


def available() -> bool:
    try:
        import pyoidn  # noqa: F401
    except ImportError:
        return False
    return True


def require():
    """A one-line ``ValueError`` where ``pyoidn`` is not installed."""
    if not available():
        raise ValueError(MISSING)


def denoise(color, albedo=None, normal=None) -> np.ndarray:
    """``color`` (H, W, 3, linear HDR) denoised by OIDN with the guides
    (albedo within [0, 1], unit normals; either may be ``None``)."""
    import pyoidn

    f = lambda a: None if a is None else np.ascontiguousarray(a, np.float32)  # noqa: E731
    return np.asarray(pyoidn.denoise(f(color), f(albedo), f(normal), hdr=True))


def guides(albedo, normal):
    """The developed guide layers as OIDN wants them: the albedo clipped to
    [0, 1], the normals (pixel means of unit vectors) renormalised."""
    n = np.linalg.norm(normal, axis=-1, keepdims=True)
    return np.clip(albedo, 0.0, 1.0), np.where(n > 1e-8, normal / np.maximum(n, 1e-8), 0.0)


def denoise_image(image: np.ndarray, at: dict) -> np.ndarray:
    """``image`` (H, W, C) with its RGB (channels 0-2) denoised, the guides
    read from the channels ``at['albedo']`` and ``at['normal']`` (the first
    of three each)."""
    a, n = at['albedo'], at['normal']
    albedo, normal = guides(image[..., a:a + 3], image[..., n:n + 3])
    out = np.array(image, dtype=np.float32)
    out[..., :3] = denoise(image[..., :3], albedo, normal)
    return out
