"""Scenes with a known answer."""

import mitsuba as mi
import numpy as np
import pytest

from conftest import centre_camera, splat_integrator

RHO, LE = 0.5, 1.0


def closed_sphere(res=24):
    """Camera at the centre of a closed sphere that emits LE inwards and
    reflects diffusely with albedo RHO."""
    return mi.load_dict({
        'type': 'scene',
        'sphere': {'type': 'sphere', 'radius': 1.0, 'flip_normals': True,
                   'bsdf': {'type': 'diffuse', 'reflectance': {'type': 'rgb', 'value': RHO}},
                   'emitter': {'type': 'area', 'radiance': {'type': 'rgb', 'value': LE}}},
        'sensor': centre_camera(res)})


@pytest.mark.parametrize('max_depth, expected', [
    (1, LE),                                   # visible emission only
    (2, LE * (1 + RHO)),                       # + direct light
    (3, LE * (1 + RHO + RHO ** 2)),            # + first indirect bounce (cached)
    (4, LE * (1 + RHO + RHO ** 2 + RHO ** 3)),  # records gather one more bounce
])
def test_closed_sphere(max_depth, expected):
    """Inside a closed emitting sphere every pixel is LE (1 + rho + ... ):
    counting the hits' own emission in the records would give
    LE (1 + 2 rho + rho^2) at max_depth 3."""
    integ = splat_integrator(max_depth=max_depth, emitter_samples=8, hemisphere_samples=512)
    img = np.array(mi.render(closed_sphere(), integrator=integ, spp=4))
    assert np.all(np.isfinite(img))
    assert abs(img.mean() - expected) < 0.01 * expected
    assert np.abs(img - expected).max() < 0.08 * expected
    if max_depth >= 3:
        rec = integ.cache.to_numpy()
        # Irradiance of the records: pi * (light reflected by the walls)
        E_expected = np.pi * RHO * LE * (1 + (RHO if max_depth == 4 else 0))
        assert abs(rec['E'].mean() - E_expected) < 0.02 * E_expected
        assert np.abs(rec['E'] - E_expected).max() < 0.1 * E_expected
