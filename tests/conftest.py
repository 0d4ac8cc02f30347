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


def centre_camera(res):
    """A camera at the origin looking down +z (60 degrees, box filter): the
    view from the centre of the closed spheres of the analytic tests."""
    return {'type': 'perspective', 'fov': 60,
            'to_world': mi.ScalarTransform4f().look_at(origin=[0, 0, 0], target=[0, 0, 1],
                                                       up=[0, 1, 0]),
            'film': {'type': 'hdrfilm', 'width': res, 'height': res, 'rfilter': {'type': 'box'}}}


def splat_integrator(**params):
    return mi.load_dict({'type': 'radiance_cache_splat', **params})


@pytest.fixture(scope='session')
def cornell_small():
    return cornell(48)
