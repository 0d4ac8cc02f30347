"""Every scene in scenes/ loads, names the integrator and renders finite,
non-negative images with records (tiny resolution)."""

import mitsuba as mi
import numpy as np
import pytest

from conftest import SCENES

FILES = sorted(SCENES.glob('*.xml'))


@pytest.mark.parametrize('path', FILES, ids=[p.stem for p in FILES])
def test_scene_renders(path):
    scene = mi.load_file(str(path), res=16, spp=1)
    integ = scene.integrator()
    assert type(integ).__name__ == 'RadianceCacheSplatIntegrator'
    img = np.array(mi.render(scene, spp=1))
    assert img.shape == (16, 16, 3)
    assert np.all(np.isfinite(img)) and img.min() >= 0 and img.mean() > 0
    assert integ.stats['records'] > 0 and integ.stats['converged']


def test_the_paper_scenes_are_there():
    names = {p.stem for p in FILES}
    assert {'cornell_box', 'cornell_glossy', 'sponza', 'sibenik', 'sponza_sky',
            'sponza_sun_sky'} <= names
    tris = {name: sum(s.face_count() for s in
                      mi.load_file(str(SCENES / f'{name}.xml'), res=8).shapes()
                      if hasattr(s, 'face_count'))
            for name in ('cornell_glossy', 'sponza', 'sibenik')}
    # the paper's Table 1 and Fig. 8c: Sponza 66K and Sibenik 80K triangles,
    # the glossy box's walls subdivided to about 1K (this Sibenik has 6% fewer)
    assert 900 <= tris['cornell_glossy'] <= 1100
    assert abs(tris['sponza'] - 66_000) <= 0.03 * 66_000, tris
    assert abs(tris['sibenik'] - 80_000) <= 0.08 * 80_000, tris
