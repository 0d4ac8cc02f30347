"""Procedural scenes for tests and benchmarks: cases where caching methods
are known to struggle, built in code so that they need no files."""

from __future__ import annotations

import mitsuba as mi
import numpy as np


def lawn(res: int, poles: int = 1600, seed: int = 1) -> mi.Scene:
    """A ground plane under a sun and a sky with ``poles`` thin cylinders
    (one BSDF each) seen from above at an angle, ``res`` x ``res``: records
    pile up along thin features, placement needs many passes, and every
    kernel that evaluates BSDFs dispatches over all of them."""
    T = mi.ScalarTransform4f
    d = {'type': 'scene',
         'sensor': {'type': 'perspective', 'fov': 50,
                    'to_world': T().look_at(origin=[0, -12, 6], target=[0, 0, 0], up=[0, 0, 1]),
                    'film': {'type': 'hdrfilm', 'width': res, 'height': res,
                             'rfilter': {'type': 'box'}}},
         'sky': {'type': 'constant', 'radiance': {'type': 'rgb', 'value': 1.0}},
         'sun': {'type': 'directional', 'direction': [0.3, 0.5, -1],
                 'irradiance': {'type': 'rgb', 'value': 3.0}},
         'ground': {'type': 'rectangle', 'to_world': T().scale(10), 'bsdf': {'type': 'diffuse'}}}
    rng = np.random.default_rng(seed)
    for i in range(poles):
        x, y = rng.uniform(-9, 9, 2)
        d[f'pole{i}'] = {'type': 'cylinder', 'p0': [x, y, 0], 'p1': [x, y, 1.5],
                         'radius': 0.02, 'bsdf': {'type': 'diffuse'}}
    return mi.load_dict(d)
