"""Shared fixtures.  The variant defaults to llvm_ad_rgb; set MI_SPLAT_VARIANT
(e.g. cuda_ad_rgb) to run the same suite on another backend."""

import os
import pathlib

import mitsuba as mi
import pytest

VARIANT = os.environ.get('MI_SPLAT_VARIANT', 'llvm_ad_rgb')
mi.set_variant(VARIANT)

import mi_splat  # noqa: E402  (registers the plugin for the variant set above)

ROOT = pathlib.Path(__file__).resolve().parents[1]
SCENES = ROOT / 'scenes'
DATA = pathlib.Path(__file__).resolve().parent / 'data'


from mi_splat.evaluation.metrics import relmse  # noqa: E402,F401  (used by the tests)


def cornell(res=64, **params):
    return mi.load_file(str(SCENES / 'cornell_box.xml'), res=res, **params)


def splat_integrator(**params):
    return mi.load_dict({'type': 'radiance_cache_splat', **params})


@pytest.fixture(scope='session')
def cornell_small():
    return cornell(48)
