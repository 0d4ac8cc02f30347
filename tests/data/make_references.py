"""Regenerate the references the tests use:
python tests/data/make_references.py [NAME ...]  (default: the missing ones)

* ``<scene>_<res>_path3_<spp>spp.npy``: Mitsuba's `path` (max_depth=3) of a
  scene of scenes/, averaged over many samples (the file name states scene,
  resolution, depth and sample count);
* ``bsdf_references.npz``: `path` of every BSDF of tests/test_materials.py
  in each of its places (``PLACES``: scene, depth, spp), keyed
  ``<place>/<bsdf>``, with the version of those scenes.
"""

import pathlib
import sys

import mitsuba as mi
import numpy as np

mi.set_variant('llvm_ad_rgb')
import mi_splat  # noqa: E402,F401
from mi_splat.reference import load_scene, render_path  # noqa: E402

HERE = pathlib.Path(__file__).resolve().parent
SCENES = HERE.parents[1] / 'scenes'
REFERENCES = [('cornell_box', 128, 16384), ('cornell_glossy', 128, 16384)]


def bsdf_references(wanted):
    sys.path.insert(0, str(HERE.parent))
    import test_materials as tm
    out = {}
    if tm.REFERENCES.exists():
        with np.load(tm.REFERENCES) as f:
            if int(f['version']) == tm.REFERENCES_VERSION:
                out = {k: f[k] for k in f.files if k != 'version'}
    for place, (make, depth, spp) in tm.PLACES.items():
        for name, bsdf in tm.BSDFS.items():
            key = f'{place}/{name}'
            if (wanted and name not in wanted and place not in wanted) or \
                    (not wanted and key in out):
                continue
            try:
                scene = make(bsdf())
            except RuntimeError:        # (a plugin this build lacks in RGB)
                continue
            n = spp * tm.NOISY.get(name, 1) if place == 'cornell' else spp
            out[key] = render_path(scene, n, max_depth=depth, show_progress=False)
            print(key, n, float(out[key].mean()), file=sys.stderr, flush=True)
            np.savez_compressed(tm.REFERENCES, version=tm.REFERENCES_VERSION, **out)
    for depth, (spp, _) in tm.GLASS.items():
        key = f'glass/{depth}'
        if (wanted and 'glass' not in wanted) or (not wanted and key in out):
            continue
        scene = tm.cornell_sphere_scene({'type': 'dielectric'}, radius=0.3)
        out[key] = render_path(scene, spp, max_depth=depth, show_progress=False)
        print(key, spp, float(out[key].mean()), file=sys.stderr, flush=True)
        np.savez_compressed(tm.REFERENCES, version=tm.REFERENCES_VERSION, **out)


if __name__ == '__main__':
    wanted = sys.argv[1:]
    for name, res, spp in REFERENCES:
        out = HERE / f'{name}_{res}_path3_{spp}spp.npy'
        if (wanted and name not in wanted) or (not wanted and out.exists()):
            continue
        img = render_path(load_scene(SCENES / f'{name}.xml', res), spp, max_depth=3,
                          show_progress=True)
        np.save(out, img)
        print(out, img.shape, float(img.mean()), file=sys.stderr)
    bsdf_references(wanted)
