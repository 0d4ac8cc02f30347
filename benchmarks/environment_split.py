"""Environment maps: how much of the map the records gather and how much is
sampled per pixel, against ``path`` at the same spp.

    python benchmarks/environment_split.py [--scenes bsdf_diffuse_textured,...]
        [--spp 8,64] [--relvar none,0.0025,0] [--docs ../shared/scenes/mitsuba-docs]

Per documentation scene (128 px, the scene's own ``max_depth``, a 1024-spp
``path`` reference cached as ``check`` caches it) and spp: ``path``, then
``radiance_cache_splat`` with ``lights.RECORD_RELVAR`` set to each of
``--relvar`` (``none``: no split, the whole map in the records; ``0``:
split at the lowest ratio; the default 2.5e-3) and with
``direct_light='exact'`` (the whole map sampled per pixel).  Prints relMSE,
the relMSE of 8 x 8 block means (blotches), the warm time, the records and
the split.  docs/measurements.md, "Environment light without blotches".
"""

from __future__ import annotations

import argparse
import pathlib

ROOT = pathlib.Path(__file__).resolve().parents[1]


def main():
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--scenes', default='bsdf_diffuse_textured,bsdf_plastic_default,'
                                       'shape_sphere_basic,bsdf_roughplastic_diffuse')
    p.add_argument('--spp', default='8,64')
    p.add_argument('--relvar', default='none,0.0025,0')
    p.add_argument('--docs', default=str(ROOT.parent / 'shared' / 'scenes' / 'mitsuba-docs'))
    p.add_argument('--res', type=int, default=128)
    args = p.parse_args()

    import mitsuba as mi
    mi.set_variant('llvm_ad_rgb')
    import mi_splat  # noqa: F401
    from mi_splat import check, lights
    from mi_splat.evaluation.metrics import relmse
    from mi_splat.evaluation.timing import timed

    docs = pathlib.Path(args.docs)
    search = [docs / 'common', docs / 'docs' / 'scenes']
    default = lights.RECORD_RELVAR
    variants = [('relvar', None if v == 'none' else float(v)) for v in args.relvar.split(',')]
    variants.append(('exact', default))
    for name in args.scenes.split(','):
        path = docs / 'docs' / 'scenes' / f'{name}.xml'
        scene = check._load(path, search, 8, args.res)
        depth = check.integrator_depth(scene)[1]
        row = check.Row(scene=str(path), status='', max_depth=depth,
                        size=check._resize(scene, args.res))
        ref = check._reference(path, scene, row, 1024, None).image
        pth = mi.load_dict({'type': 'path', 'max_depth': depth})
        for spp in (int(s) for s in args.spp.split(',')):
            mi.render(scene, integrator=pth, spp=spp, seed=3)
            img, t = timed(lambda: mi.render(scene, integrator=pth, spp=spp, seed=4))
            print(f'{name:28s} {spp:3d} spp  path                  {t:6.2f} s  relMSE '
                  f'{relmse(img, ref):.2e}  blurred {check.blurred_relmse(img, ref):.2e}',
                  flush=True)
            for how, relvar in variants:
                lights.RECORD_RELVAR = float('inf') if relvar is None else relvar
                params = {'direct_light': 'exact'} if how == 'exact' else {}
                splat = mi.load_dict({'type': 'radiance_cache_splat', 'max_depth': depth,
                                      **params})
                splat.render(scene, spp=spp, seed=0)
                splat.clear_cache()
                img, t = timed(lambda: splat.render(scene, spp=spp, seed=1))
                st = splat.stats
                label = "direct_light='exact'" if how == 'exact' else f'RECORD_RELVAR {relvar}'
                split = '; '.join(r['reason'] for r in st['lights'] if r['route'] == 'sampled')
                print(f'{name:28s} {spp:3d} spp  {label:21s} {t:6.2f} s  relMSE '
                      f'{relmse(img, ref):.2e}  blurred {check.blurred_relmse(img, ref):.2e}  '
                      f'records {st["records"]}  sampled: {split or "-"}', flush=True)
            lights.RECORD_RELVAR = default


if __name__ == '__main__':
    main()
