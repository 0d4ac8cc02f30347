"""OIDN (optional extra): path + OIDN, the denoised baseline of the charts,
and the splat's own image denoised (``denoise``) with its G-buffer's guides."""

import mitsuba as mi
import numpy as np
import pytest

from conftest import DATA, cornell, splat_integrator

from mi_splat import denoiser
from mi_splat.evaluation import denoise
from mi_splat.evaluation.metrics import relmse

needs_oidn = pytest.mark.skipif(not denoise.available(),
                                reason='pyoidn not installed (pip install -e .[denoise])')


@needs_oidn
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


@needs_oidn
def test_splat_denoised_with_its_own_guides():
    """``denoise=True``: the splat's image through OIDN with the G-buffer's
    albedo and normals (the ``albedo`` and ``normal`` layers, which equal
    Mitsuba's ``aov`` integrator's on this diffuse scene).  With the direct
    light at one ray per sample (noisy), unfiltered (``direct_filter=0``),
    and 4 spp, the error against the converged reference falls by more
    than a fifth (measured: 1.19e-3 to 8.7e-4; at the default 3 rays per
    sample the direct light is nearly clean at 128^2, and the gain is 7%;
    with the direct filter's radius at 128^2, 1.02e-3 to 8.9e-4), the mean within 1%; the guides
    leave the image unless asked for as AOVs, and the denoiser's time is a
    stage of its own."""
    scene = cornell(128)
    ref = np.load(DATA / 'cornell_box_128_path3_16384spp.npy')
    plain = np.array(mi.render(scene, integrator=splat_integrator(
        direct_supersampling=1, direct_filter=0), spp=4, seed=2))
    integ = splat_integrator(denoise=True, direct_supersampling=1, direct_filter=0)
    img = np.array(mi.render(scene, integrator=integ, spp=4, seed=2))
    assert img.shape == plain.shape == ref.shape
    assert relmse(img, ref) < 0.8 * relmse(plain, ref), (relmse(img, ref), relmse(plain, ref))
    assert abs(img.mean() - ref.mean()) < 0.01 * ref.mean()
    assert integ.stats['seconds']['denoise'] > 0
    guides = np.array(mi.render(scene, integrator=splat_integrator(aovs='albedo,normal',
                                                                   denoise=True), spp=4, seed=2))
    assert guides.shape[-1] == 9
    aov = np.array(mi.render(scene, integrator=mi.load_dict(
        {'type': 'aov', 'aovs': 'a:albedo,n:sh_normal'}), spp=4, seed=2))
    assert np.abs(guides[..., 3:6] - aov[..., :3]).mean() < 0.01
    assert np.abs(guides[..., 6:9] - aov[..., 3:6]).mean() < 0.02


def test_denoise_without_oidn_is_refused_at_load(monkeypatch):
    """Asked for without ``pyoidn``: one line at load that names the extra
    (Mitsuba's loader wraps it in its own context)."""
    monkeypatch.setattr(denoiser, 'available', lambda: False)
    with pytest.raises(Exception, match=r"pip install 'mi_splat\[denoise\]'"):
        splat_integrator(denoise=True)
