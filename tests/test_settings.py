"""Every parameter and internal setting of the settings table: its
default, its bounds, its choices and its error message, at load time; the
documented parameters are the ones the README promises."""

import math

import pytest

from conftest import splat_integrator
from mi_splat.settings import DOCUMENTED, PARAMETERS, read

BY_NAME = {p.name: p for p in PARAMETERS}

# What the README's parameter table promises a user (written here, not
# read from the table: a changed default or a new parameter fails)
README_DEFAULTS = {'accuracy': 0.15, 'max_depth': 3, 'hemisphere_samples': 512,
                   'direct_light': 'auto', 'emitter_samples': 1, 'bsdf_samples': 1,
                   'hide_emitters': False, 'max_records': 500_000, 'radiance_accuracy': 0.2,
                   'aovs': '', 'denoise': False, 'experimental': ''}


def test_documented_parameters_are_the_readme_s():
    assert [p.name for p in DOCUMENTED] == list(README_DEFAULTS)
    assert splat_integrator().parameters() == README_DEFAULTS
    assert len(DOCUMENTED) <= 12


def rejected(name, value):
    # (hide_emitters is type-checked by Mitsuba's SamplingIntegrator first)
    with pytest.raises(Exception, match=f"radiance_cache_splat: '{name}' must|"
                                        f'"{name}" has the wrong type'):
        splat_integrator(**{name: value})


@pytest.mark.parametrize('p', PARAMETERS, ids=[p.name for p in PARAMETERS])
def test_parameter(p):
    def value(**params):
        return getattr(splat_integrator(**params).settings, p.name)
    integ = splat_integrator()
    assert getattr(integ.settings, p.name) == p.default
    if p.kind is bool:
        rejected(p.name, 'yes')
        assert value(**{p.name: not p.default}) == (not p.default)
        return
    if p.kind is str:
        rejected(p.name, 'no-such-choice')
        for v in p.choices or p.items:
            assert value(**{p.name: v}) == v
        return
    rejected(p.name, 'many')
    lo = getattr(integ.settings, p.lo) if isinstance(p.lo, str) else p.lo
    lo_open = p.lo_open
    if lo == 'auto':             # bounded by an 'auto' parameter: positive at load time
        lo, lo_open = 0.0, True
    if lo is not None:
        rejected(p.name, lo if lo_open else lo - 1)
        ok = lo + (0.5 if p.kind is float else 1) if lo_open else lo
        if p.hi is not None:
            ok = min(ok, p.hi)
        if ok not in p.exclude:
            assert value(**{p.name: ok}) == ok
    if p.hi is not None:
        rejected(p.name, p.hi + 1)
        assert value(**{p.name: p.hi}) == p.hi
    for value in p.exclude:
        rejected(p.name, value)
    if p.kind is int:
        rejected(p.name, 2.5)
    else:
        rejected(p.name, math.nan)
        rejected(p.name, math.inf)
    if p.auto:
        assert value(**{p.name: 'auto'}) == 'auto'


def test_parameters_round_trip():
    """parameters() gives a dict load_dict accepts, for the same settings."""
    integ = splat_integrator(accuracy=0.3, weighting='smooth', hsh_order=4, aovs='weight')
    again = splat_integrator(**integ.parameters())
    assert again.settings == integ.settings


def test_rules_over_several_parameters():
    with pytest.raises(ValueError, match='cannot both be 0'):
        read({'emitter_samples': 0, 'bsdf_samples': 0})
    with pytest.raises(ValueError, match="its 'min_radius'"):
        read({'experimental': 'min_radius=5, max_radius=4'})


def test_internal_settings_only_through_experimental():
    """An internal setting given as a parameter says how to pass it; an
    unknown name, inside ``experimental`` or out, is refused naming it."""
    with pytest.raises(ValueError, match="'min_radius' is an internal setting: pass it as "
                                         "'experimental': 'min_radius=...'"):
        read({'min_radius': 4.0})
    with pytest.raises(ValueError, match="unknown parameter 'radius'"):
        read({'radius': 'hemicube'})
    with pytest.raises(ValueError, match="entry 'neighbour_clamp=true'"):
        read({'experimental': 'neighbour_clamp=true'})
    s = read({'experimental': ' min_radius = 4, gradients=false ,placement=sequential'})
    assert (s.min_radius, s.gradients, s.placement) == (4.0, False, 'sequential')
    assert read({'experimental': s.as_dict()['experimental']}) == s


def test_parameters_doc_is_the_table():
    """docs/parameters.md is generated from the table (and kept so)."""
    from conftest import ROOT
    from mi_splat.settings import markdown_table
    assert markdown_table() in (ROOT / 'docs' / 'parameters.md').read_text()


def test_auto_min_radius_scales_with_the_film():
    """``min_radius='auto'`` is 8 sqrt(s / 1000) pixels for a film of
    s = sqrt(width height) pixels, at most ``max_radius``: at 250 x 250 the
    same records as 4 pixels given outright."""
    import mitsuba as mi
    import numpy as np

    from conftest import cornell
    from mi_splat.settings import min_radius_pixels
    assert min_radius_pixels('auto', (1000, 1000)) == 8.0
    assert min_radius_pixels('auto', (2000, 500)) == 8.0
    assert min_radius_pixels('auto', (512, 512)) == pytest.approx(5.724, abs=1e-3)
    assert min_radius_pixels(3.0, (512, 512)) == 3.0
    scene = cornell(250)
    caches = []
    for params in ({}, {'min_radius': 4.0}, {'max_radius': 3.0},
                   {'min_radius': 3.0, 'max_radius': 3.0}):
        integ = splat_integrator(hemisphere_samples=32, **params)
        mi.render(scene, integrator=integ, spp=1, seed=1)
        caches.append(integ.cache.to_numpy())
    for a, b in ((0, 1), (2, 3)):
        for k in caches[a]:
            np.testing.assert_array_equal(caches[a][k], caches[b][k])
    assert len(caches[2]['R']) > len(caches[0]['R'])
