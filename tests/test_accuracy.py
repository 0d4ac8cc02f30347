"""Accuracy against a converged `path` reference (max_depth=3).

The reference (tests/data/cornell_box_128_path3_16384spp.npy) is Mitsuba's
path tracer at 16384 spp, made by tests/data/make_references.py; its own
noise is about 1e-5 in relMSE.  Measured (llvm_ad_rgb, seed 0): relMSE 1.25e-3
at a = 0.3, 0.98e-3 at a = 0.15, 0.89e-3 at a = 0.1; about 0.6e-3 of it is
direct-light noise at 16 spp x 8 emitter samples.
"""

import numpy as np
import pytest

from conftest import DATA, cornell, relmse, splat_integrator

import mitsuba as mi

BOUND = 1.5e-3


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
    return out


def test_cornell_box_within_bound(errors):
    assert errors[0.15] < BOUND, errors


def test_error_falls_as_accuracy_tightens(errors):
    assert errors[0.1] < errors[0.15] < errors[0.3], errors


def test_indirect_is_the_cached_part(reference):
    """Without records (max_depth=2) the image misses the bounce: the cache,
    not direct light, is what brings the error down to the bound."""
    integ = splat_integrator(max_depth=2, emitter_samples=8)
    img = np.array(mi.render(cornell(128), integrator=integ, spp=16, seed=0))
    assert relmse(img, reference) > 20 * BOUND
