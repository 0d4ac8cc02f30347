"""Shared fixtures.  The variant defaults to llvm_ad_rgb; set MI_SPLAT_VARIANT
(e.g. cuda_ad_rgb) to run the same suite on another backend."""

import os
import pathlib

import mitsuba as mi
import numpy as np
import pytest

VARIANT = os.environ.get('MI_SPLAT_VARIANT', 'llvm_ad_rgb')
mi.set_variant(VARIANT)

import mi_splat  # noqa: E402  (registers the plugin for the variant set above)

ROOT = pathlib.Path(__file__).resolve().parents[1]
SCENES = ROOT / 'scenes'
DATA = pathlib.Path(__file__).resolve().parent / 'data'


def relmse(img, ref, eps=1e-2):
    """Relative mean squared error, as in the evaluation of the paper's kind."""
    img, ref = np.asarray(img, np.float64), np.asarray(ref, np.float64)
    return float(np.mean((img - ref) ** 2 / (ref ** 2 + eps)))


def cornell(res=64, **params):
    return mi.load_file(str(SCENES / 'cornell_box.xml'), res=res, **params)


def splat_integrator(**params):
    return mi.load_dict({'type': 'radiance_cache_splat', **params})


@pytest.fixture(scope='session')
def cornell_small():
    return cornell(48)
