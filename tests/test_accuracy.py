"""Accuracy against a converged `path` reference (max_depth=3).

The reference (tests/data/cornell_box_128_path3_16384spp.npy) is Mitsuba's
path tracer at 16384 spp, made by tests/data/make_references.py; its own
noise is about 1e-5 in relMSE.  Measured (llvm_ad_rgb, 16 spp x 8 emitter
samples stratified across the pixel, 3 direct-light rays per sample, records'
radii from their Hessian length; seeds 0 and 1): relMSE 2.7e-4, 3.1e-4 at
a = 0.3, 1.5e-4, 1.8e-4 at a = 0.15, 1.9e-4, 1.8e-4 at a = 0.1 (with the
harmonic mean distance: 6.6e-4, 4.0e-4, 2.2e-4).  At 128^2 and a = 0.1, 79%
of the records are held at the minimum splat radius (2.9 pixels): the
image cannot resolve a tighter cache, and what is left is the one-pixel row
where the ceiling runs into the 1-cm gap above the light (half the pixel
dark), which no record's rays resolve.
"""

import numpy as np
import pytest

from conftest import DATA, SCENES, cornell, relmse, splat_integrator

import mitsuba as mi

BOUND = 7e-4


@pytest.fixture(scope='module')
def reference():
    return np.load(DATA / 'cornell_box_128_path3_16384spp.npy')


@pytest.fixture(scope='module')
def errors(reference):
    out = {}
    scene = cornell(128)
    for a in (0.3, 0.15, 0.1):
        integ = splat_integrator(accuracy=a, emitter_samples=8, hemisphere_samples=512)
        img = np.array(mi.render(scene, integrator=integ, spp=16, seed=0))
        assert np.all(np.isfinite(img)) and img.min() >= 0
        out[a] = relmse(img, reference)
        out[a, 'clamped'] = integ.stats['clamped']['irradiance']['min'] / integ.stats['records']
    return out


def test_cornell_box_within_bound(errors):
    assert errors[0.15] < BOUND, errors


def test_error_falls_as_accuracy_tightens(errors):
    """Tighter is better while the image can resolve the records (a = 0.3 to
    0.15: 1.8x less error); at a = 0.1 most records are held at the minimum
    splat radius, and the error stays within the seeds' spread of a = 0.15's."""
    assert errors[0.15] < 0.7 * errors[0.3], errors
    assert errors[0.1, 'clamped'] > 0.7 and errors[0.1] < 1.4 * errors[0.15], errors


def test_indirect_is_the_cached_part(reference):
    """The records carry the first bounce, all of it: the full render less a
    direct-only one (max_depth=2) has the mean of the reference less `path`
    at max_depth 2, within 1.5% (measured: -0.7%; the bounce is 14% of the
    image), and without it the image is far from the reference."""
    scene = cornell(128)
    full = np.array(mi.render(scene, integrator=splat_integrator(emitter_samples=8),
                              spp=16, seed=0))
    direct = np.array(mi.render(scene, integrator=splat_integrator(max_depth=2,
                                                                   emitter_samples=8),
                                spp=16, seed=0))
    path2 = np.array(mi.render(scene, integrator=mi.load_dict({'type': 'path', 'max_depth': 2}),
                               spp=512, seed=1))
    bounce_ref = (reference - path2).mean()
    assert bounce_ref > 0.1 * reference.mean()
    assert (full - direct).mean() == pytest.approx(bounce_ref, rel=0.015)
    assert relmse(direct, reference) > 20 * BOUND


# ----------------------------------------------------------------------------
#        Glossy Cornell box (Phong-20 back wall): radiance caching
# ----------------------------------------------------------------------------
# Reference: tests/data/cornell_glossy_128_path3_16384spp.npy.  Measured
# (llvm_ad_rgb, seed 0, 16 spp x 8 emitter samples, 512 rays per record,
# auto order 7, 4-pixel minimum splat radius): relMSE 4.2e-4 in all at
# radiance_accuracy 0.2; on the glossy wall 4.5e-4, 2.9e-4, 2.4e-4 at
# radiance_accuracy 0.4, 0.2, 0.1 (54, 114, 156 radiance records), and
# 4.6e-3 with its glossy indirect light left out.

GLOSSY_BOUND = 7e-4


@pytest.fixture(scope='module')
def glossy_errors():
    reference = np.load(DATA / 'cornell_glossy_128_path3_16384spp.npy')
    scene = mi.load_file(str(SCENES / 'cornell_glossy.xml'), res=128)
    out = {}
    for ra in (0.4, 0.2, 0.1):
        integ = splat_integrator(accuracy=0.15, radiance_accuracy=ra, emitter_samples=8,
                                 hemisphere_samples=512)
        layers = integ.render_layers(scene, spp=16, seed=0)
        for name in ('rgb', 'direct', 'indirect', 'glossy', 'irradiance'):
            assert np.all(np.isfinite(layers[name])) and layers[name].min() >= 0, name
        wall = layers['glossy'].sum(-1) > 0
        img = layers['rgb']
        out[ra] = {'all': relmse(img, reference), 'wall': relmse(img[wall], reference[wall]),
                   'records': integ.stats['radiance_records']}
        if ra == 0.2:
            without = img - layers['glossy']
            out['no_glossy'] = relmse(without[wall], reference[wall])
    return out


def test_glossy_cornell_within_bound(glossy_errors):
    assert glossy_errors[0.2]['all'] < GLOSSY_BOUND, glossy_errors


def test_glossy_error_falls_as_radiance_accuracy_tightens(glossy_errors):
    e = glossy_errors
    assert e[0.1]['wall'] < e[0.4]['wall'], e
    assert e[0.1]['records'] > e[0.2]['records'] > e[0.4]['records'], e


def test_glossy_indirect_is_the_radiance_cache(glossy_errors):
    """Leaving the radiance records' light out multiplies the wall's error."""
    assert glossy_errors['no_glossy'] > 4 * glossy_errors[0.2]['wall'], glossy_errors
