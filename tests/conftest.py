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
    """``radiance_cache_splat`` with ``params``; internal settings among them
    (:data:`mi_splat.settings.EXPERIMENTAL`) go through ``experimental``."""
    from mi_splat import settings
    return mi.load_dict({'type': 'radiance_cache_splat', **settings.split_experimental(params)})


@pytest.fixture(scope='session')
def cornell_small():
    return cornell(48)


def sector_mask(d, rec):
    """NumPy reference of records' directional reach (``sector_bound``):
    for offsets ``d = p - p_k`` (..., K, 3), whether each lies within record
    k's reach ``rec['near'][k, sector]`` toward its azimuth sector in the
    tangent plane of ``mi.Frame3f(n_k)`` (all true without ``near``)."""
    if 'near' not in rec:
        return np.ones(d.shape[:-1], bool)
    from mi_splat.records import SECTORS
    frame = mi.Frame3f(mi.Vector3f(np.asarray(rec['n'], np.float32).T))
    s, t = np.array(frame.s).T, np.array(frame.t).T                 # (K, 3)
    phi = np.arctan2(np.sum(d * t, -1), np.sum(d * s, -1)) % (2 * np.pi)
    sector = np.minimum((phi * SECTORS / (2 * np.pi)).astype(int), SECTORS - 1)
    reach = np.take_along_axis(np.broadcast_to(rec['near'], d.shape[:-2] + rec['near'].shape),
                               sector[..., None], -1)[..., 0]
    return np.linalg.norm(d, axis=-1) <= reach


class RayCounter:
    """Counts the rays a block of code casts through ``mi.Scene``'s
    ``ray_intersect`` and ``ray_test`` from Python (every active lane of
    every call, in symbolic loops too: an atomic add in the kernel that
    traces the ray), independently of the integrator's own ``stats['rays']``.
    Rays Mitsuba casts from C++ (its ``path`` integrator) are not seen."""

    NAMES = ('ray_intersect', 'ray_test')

    def __enter__(self):
        import drjit as dr
        self.count = dr.zeros(mi.UInt32, 1)
        self._orig = {name: getattr(mi.Scene, name) for name in self.NAMES}
        for name, orig in self._orig.items():
            setattr(mi.Scene, name, self._counted(orig))
        return self

    def _counted(self, orig):
        import drjit as dr

        def counted(scene, ray, *args, **kwargs):
            active = kwargs.get('active', args[-1] if args and isinstance(args[-1], mi.Bool)
                                else True)
            lanes = dr.full(mi.Bool, True, dr.width(ray.o)) & mi.Bool(active)
            dr.scatter_reduce(dr.ReduceOp.Add, self.count, mi.UInt32(1), mi.UInt32(0), lanes)
            return orig(scene, ray, *args, **kwargs)
        return counted

    def __exit__(self, *exc):
        for name, orig in self._orig.items():
            setattr(mi.Scene, name, orig)
        return False

    @property
    def rays(self) -> int:
        return int(self.count[0])
