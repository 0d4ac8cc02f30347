"""Mitsuba's documentation scenes (``../shared/scenes/mitsuba-docs``, read in
place, never copied): a sample of them renders within 3% of ``path``'s
brightness, with an error blurred over 8 x 8 pixels at most twice
``path``'s at the same spp and no NaN, or is refused with its reason.  The
whole folder goes through ``python -m mi_splat check`` (docs/measurements.md,
"Mitsuba's documentation scenes")."""

import os
import pathlib

import mitsuba as mi
import numpy as np
import pytest

from conftest import ROOT
from mi_splat import check

DOCS = pathlib.Path(os.environ.get('MI_SPLAT_DOCS_SCENES',
                                   ROOT.parent / 'shared' / 'scenes' / 'mitsuba-docs'))
pytestmark = pytest.mark.skipif(not (DOCS / 'docs' / 'scenes').is_dir(),
                                reason=f'Mitsuba documentation scenes not found at {DOCS} '
                                       '(set MI_SPLAT_DOCS_SCENES)')
SEARCH = [DOCS / 'common', DOCS / 'docs' / 'scenes']
RES, SPP = 64, 16


def load(name):
    scene = check._load(DOCS / 'docs' / 'scenes' / f'{name}.xml', SEARCH, SPP, RES)
    check._resize(scene, RES)
    return scene, check.integrator_depth(scene)[1]


# envmap-lit (the museum's windows: split by the records' variance), a
# Cornell box with an area light, a rough conductor and a textured diffuse
# material under the envmap, a spot light
@pytest.mark.parametrize('name', ['bsdf_diffuse_textured', 'integrator_depth_2',
                                  'bsdf_roughplastic_diffuse', 'emitter_spot_texture'])
def test_docs_scene_matches_path(name):
    scene, depth = load(name)
    integ = mi.load_dict({'type': 'radiance_cache_splat', 'max_depth': depth})
    img = np.array(integ.render(scene, spp=SPP, seed=1))[..., :3]
    pth = mi.load_dict({'type': 'path', 'max_depth': depth})
    ref = np.array(mi.render(scene, integrator=pth, spp=1024, seed=2))[..., :3]
    same = np.array(mi.render(scene, integrator=pth, spp=SPP, seed=3))[..., :3]
    assert np.all(np.isfinite(img))
    assert abs(img.mean() / ref.mean() - 1) < 0.03
    assert check.blurred_relmse(img, ref) <= 2 * check.blurred_relmse(same, ref)


@pytest.mark.parametrize('name, why', [('medium_homogeneous_sss', 'participating media'),
                                       ('sensor_orthographic_2', 'does not load')])
def test_docs_scene_refused_with_its_reason(name, why, tmp_path):
    row = check.check_scene(DOCS / 'docs' / 'scenes' / f'{name}.xml', RES, 4, 16, SEARCH,
                            cache_dir=tmp_path)
    assert row.status == 'refused' and why in row.reason
