"""``path`` + Intel Open Image Denoise: the competitor a user would pick.

``path`` renders the noisy image; Mitsuba's ``aov`` integrator (alone)
renders its guides, the first hit's albedo and shading normal averaged over
``min(spp, GUIDE_SPP)`` samples per pixel (OIDN wants them anti-aliased as
the image is); ``pyoidn.denoise`` (CPU, ``hdr=True``, quality ``high``)
filters it.  The time of all three is the method's time.  (An ``aov``
integrator wrapped around ``path`` gives the guides in the same render but
took twice ``path``'s time at 1000², Sibenik: guides apart are the stronger
competitor.)  ``pyoidn`` is an optional extra
(``pip install mi_splat[denoise]``); :func:`available` says whether it is
installed, and every chart and benchmark leaves the column out where not.
"""

from __future__ import annotations

import time

import drjit as dr
import mitsuba as mi
import numpy as np

# (available: what the benchmarks, the sweep and the tests import from here)
from ..denoiser import available, denoise, guides as filter_guides  # noqa: F401

GUIDES = 'albedo:albedo,nn:sh_normal'
GUIDE_SPP = 16


def path_denoised(scene: mi.Scene, spp: int, max_depth: int = 3, seed: int = 0) -> tuple:
    """``path`` at ``spp`` with its guides, denoised.  Returns ``(image,
    seconds)``: the time of both renders (evaluated) and of the denoiser."""
    path = mi.load_dict({'type': 'path', 'max_depth': max_depth})
    aov = mi.load_dict({'type': 'aov', 'aovs': GUIDES})
    dr.sync_thread()
    t = time.perf_counter()
    img = np.array(mi.render(scene, integrator=path, spp=spp, seed=seed), dtype=np.float32)
    guides = np.array(mi.render(scene, integrator=aov, spp=min(spp, GUIDE_SPP), seed=seed + 1),
                      dtype=np.float32)
    out = denoise(img[..., :3], *filter_guides(guides[..., -6:-3], guides[..., -3:]))
    return out, time.perf_counter() - t
