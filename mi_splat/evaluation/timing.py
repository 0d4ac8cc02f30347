"""Wall-clock timing of a render: the device synchronised before and after
(Dr.Jit launches kernels asynchronously, so an unsynchronised time measures
the tracing, not the work)."""

from __future__ import annotations

import time

import drjit as dr
import mitsuba as mi
import numpy as np


def timed(render) -> tuple:
    """``(image as a float32 NumPy array, seconds)`` of ``render()``; the
    seconds end when the image is evaluated, before its copy to NumPy."""
    dr.sync_thread()
    t = time.perf_counter()
    img = render()
    dr.eval(img)
    dr.sync_thread()
    seconds = time.perf_counter() - t
    return np.array(img, dtype=np.float32), seconds


def timed_render(scene, integrator, spp: int, seed: int) -> tuple:
    """:func:`timed` of ``mi.render(scene, integrator=integrator, spp=spp, seed=seed)``."""
    return timed(lambda: mi.render(scene, integrator=integrator, spp=spp, seed=seed))
