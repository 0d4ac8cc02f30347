"""``path`` + Intel Open Image Denoise: the competitor a user would pick.

One render of Mitsuba's ``aov`` integrator around ``path`` gives the noisy
image and its guides (the first hit's albedo and shading normal, each pixel
averaged over its samples, as OIDN's documentation asks for), and
``pyoidn.denoise`` (CPU, ``hdr=True``, quality ``high``) filters it.  The
time of both is the method's time.  ``pyoidn`` is an optional extra
(``pip install mi_splat[denoise]``); :func:`available` says whether it is
installed, and every chart and benchmark leaves the column out where not.
"""

from __future__ import annotations

import time

import drjit as dr
import mitsuba as mi
import numpy as np

GUIDES = 'albedo:albedo,nn:sh_normal'


def available() -> bool:
    try:
        import pyoidn  # noqa: F401
    except ImportError:
        return False
    return True


def denoise(color, albedo=None, normal=None) -> np.ndarray:
    """``color`` (H, W, 3, linear HDR) denoised by OIDN with the guides."""
    import pyoidn

    f = lambda a: None if a is None else np.ascontiguousarray(a, np.float32)  # noqa: E731
    return np.asarray(pyoidn.denoise(f(color), f(albedo), f(normal), hdr=True))


def path_denoised(scene: mi.Scene, spp: int, max_depth: int = 3, seed: int = 0,
                  integrator: dict | None = None) -> tuple:
    """``path`` at ``spp`` with its guides, denoised.  Returns ``(image,
    seconds)``: the time of the render (evaluated) and of the denoiser."""
    inner = integrator or {'type': 'path', 'max_depth': max_depth}
    aov = mi.load_dict({'type': 'aov', 'aovs': GUIDES, 'integrator': inner})
    dr.sync_thread()
    t = time.perf_counter()
    img = np.array(mi.render(scene, integrator=aov, spp=spp, seed=seed), dtype=np.float32)
    nn = img[..., 6:9]
    normal = nn / np.maximum(np.linalg.norm(nn, axis=-1, keepdims=True), 1e-8)
    out = denoise(img[..., :3], np.clip(img[..., 3:6], 0.0, 1.0), normal)
    return out, time.perf_counter() - t
