"""mi_splat: Radiance Cache Splatting (Gautron et al., EGSR 2005) for Mitsuba 3.

Importing the package registers the ``radiance_cache_splat`` integrator and
the ``phong`` BSDF with Mitsuba for the current variant and for every
variant set later::

    import mitsuba as mi
    mi.set_variant('llvm_ad_rgb')
    import mi_splat
    scene = mi.load_file('scenes/cornell_box.xml')
    image = mi.render(scene, spp=4)
"""

from __future__ import annotations

import importlib

import mitsuba as mi

__all__ = ['PLUGIN_NAME', 'register', 'RecordCache', 'RadianceCache']
__version__ = '0.1.0'

PLUGIN_NAME = 'radiance_cache_splat'


def _scalar_factory(props):
    raise RuntimeError(
        f"{PLUGIN_NAME}: the '{mi.variant()}' variant is not supported; the integrator is "
        "data-parallel and needs a JIT variant such as 'llvm_ad_rgb' or 'cuda_ad_rgb'")


def register(variant: str | None = None):
    """Register the plugins for ``variant`` (default: the current one)."""
    variant = variant or mi.variant()
    if variant is None:
        return
    # The phong BSDF works in every variant
    phong = importlib.import_module('.bsdfs.phong', __name__)
    if phong.VARIANT != variant:
        phong = importlib.reload(phong)
    bsdf_cls = phong.PhongBSDF
    mi.register_bsdf(phong.PLUGIN_NAME, lambda props: bsdf_cls(props))
    if not (variant.startswith('llvm_') or variant.startswith('cuda_')):
        mi.register_integrator(PLUGIN_NAME, _scalar_factory)
        return
    if not variant.endswith('_rgb'):
        # Records, splat buffer and compositing are RGB (Color3f) throughout
        def _unsupported(props):
            raise RuntimeError(f"{PLUGIN_NAME}: the '{variant}' variant is not supported; "
                               "use an RGB variant such as 'llvm_ad_rgb' or 'cuda_ad_rgb'")
        mi.register_integrator(PLUGIN_NAME, _unsupported)
        return
    # The class derives from the variant's SamplingIntegrator: define it anew
    # for each variant (as Mitsuba does for its own Python integrators)
    module = importlib.import_module('.integrator', __name__)
    if module.VARIANT != variant:
        module = importlib.reload(module)
    cls = module.RadianceCacheSplatIntegrator
    mi.register_integrator(PLUGIN_NAME, lambda props: cls(props))


def _on_variant_change(old, new):
    register(new)


mi.detail.add_variant_callback(_on_variant_change)
register()


def __getattr__(name):
    if name in ('RecordCache', 'RadianceCache'):
        from . import records
        return getattr(records, name)
    raise AttributeError(name)
