"""path + OIDN, the denoised baseline of the charts (optional extra)."""

import mitsuba as mi
import numpy as np
import pytest

from conftest import cornell

from mi_splat.evaluation import denoise
from mi_splat.evaluation.metrics import relmse

pytestmark = pytest.mark.skipif(not denoise.available(),
                                reason='pyoidn not installed (pip install -e .[denoise])')


def test_path_denoised_is_path_with_less_noise():
    """OIDN with the aov render's albedo and normal guides brings path's
    error at 8 spp against a converged path below half of the noisy
    image's, keeping the mean within 2%."""
    scene = cornell(64)
    ref = np.array(mi.render(scene, integrator=mi.load_dict({'type': 'path', 'max_depth': 3}),
                             spp=2048, seed=1))
    noisy = np.array(mi.render(scene, integrator=mi.load_dict({'type': 'path', 'max_depth': 3}),
                               spp=8, seed=3))
    img, seconds = denoise.path_denoised(scene, 8, seed=3)
    assert img.shape == ref.shape and np.all(np.isfinite(img)) and seconds > 0
    assert relmse(img, ref) < 0.5 * relmse(noisy, ref)
    assert abs(img.mean() - ref.mean()) < 0.02 * ref.mean()
