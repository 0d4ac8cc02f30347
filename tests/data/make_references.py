"""Regenerate the small references the tests use:
python tests/data/make_references.py [SCENE ...]  (default: the missing ones)

Each is Mitsuba's `path` (max_depth=3) averaged over many samples; the file
name states scene, resolution, depth and sample count.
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
