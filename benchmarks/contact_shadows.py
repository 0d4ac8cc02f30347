"""Sky shadows from the cache: the sun-and-sky Sponza's column bases.

    python benchmarks/contact_shadows.py [--res 512] [--spp 4]

With the sky routed through the cache, its contact shadows (where a column
meets the floor, in the sky's light only) are interpolated from records.
This renders scenes/sponza_sun_sky.xml at several accuracies, with and
without gradients, and measures the error inside a crop around the
right-hand column bases (relMSE less the reference's own noise in the same
crop) and over the whole image.  It writes a figure of the crops and their
signed relative error beside the reference
(docs/charts/sponza_sun_sky_contact.png) and the numbers as JSON
(benchmarks/results/contact_shadows_<res>.json).
"""

import argparse
import json
import pathlib

import mitsuba as mi

ROOT = pathlib.Path(__file__).resolve().parents[1]
CROP = (0.58, 1.0, 0.58, 0.9)     # x0, x1, y0, y1 as fractions of the image: column bases


def main():
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--res', type=int, default=512)
    p.add_argument('--spp', type=int, default=4)
    p.add_argument('--ref-spp', type=int, default=4096)
    p.add_argument('--accuracies', default='0.3,0.1,0.05')
    args = p.parse_args()
    mi.set_variant('llvm_ad_rgb')
    import mi_splat  # noqa: F401
    from mi_splat.evaluation.metrics import relmse
    from mi_splat.evaluation.timing import timed_render
    from mi_splat.reference import noise_relmse, reference

    scene_file = ROOT / 'scenes' / 'sponza_sun_sky.xml'
    ref = reference(scene_file, args.res, spp=args.ref_spp)
    scene = mi.load_file(str(scene_file), res=args.res)
    x0, x1, y0, y1 = [int(round(f * args.res)) for f in CROP]
    crop = lambda img: img[y0:y1, x0:x1]  # noqa: E731
    crop_noise = noise_relmse(crop(ref.half_a), crop(ref.half_b))
    rows, images = [], {}
    for a in [float(v) for v in args.accuracies.split(',')]:
        for gradients in (True, False):
            integ = mi.load_dict({'type': 'radiance_cache_splat', 'accuracy': a,
                                  'experimental': f'gradients={str(gradients).lower()}'})
            timed_render(scene, integ, args.spp, 0)
            integ.clear_cache()
            img, secs = timed_render(scene, integ, args.spp, 1)
            row = {'accuracy': a, 'gradients': gradients, 'records': integ.stats['records'],
                   'seconds': secs,
                   'crop_relmse_net': relmse(crop(img), crop(ref.image)) - crop_noise,
                   'image_relmse_net': relmse(img, ref.image) - ref.noise(),
                   'crop_mean_ratio': float(crop(img).mean() / crop(ref.image).mean())}
            rows.append(row)
            images[(a, gradients)] = crop(img)
            print(json.dumps(row))
    out = ROOT / 'benchmarks' / 'results' / f'contact_shadows_{args.res}.json'
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({'crop': CROP, 'crop_reference_noise': crop_noise,
                               'reference_noise': ref.noise(), 'rows': rows}, indent=2))
    figure(crop(ref.image), images, rows, ROOT / 'docs' / 'charts' / 'sponza_sun_sky_contact.png')
    print(f'wrote {out.relative_to(ROOT)} and docs/charts/sponza_sun_sky_contact.png')


def figure(ref, images, rows, path):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    from mi_splat.io import to_srgb8

    keys = list(images)
    fig, axes = plt.subplots(2, len(keys) + 1, figsize=(2.4 * (len(keys) + 1), 4.6))
    axes[0, 0].imshow(to_srgb8(ref))
    axes[0, 0].set_title('path reference', fontsize=8)
    axes[1, 0].axis('off')
    lum = lambda im: im.mean(-1)  # noqa: E731
    for i, key in enumerate(keys, start=1):
        row = rows[i - 1]
        axes[0, i].imshow(to_srgb8(images[key]))
        axes[0, i].set_title(f"a={key[0]}, gradients {'on' if key[1] else 'off'}\n"
                             f"{row['records']} records", fontsize=8)
        err = (lum(images[key]) - lum(ref)) / (lum(ref) + 0.1)
        axes[1, i].imshow(err, cmap='RdBu_r', vmin=-0.3, vmax=0.3)
        axes[1, i].set_title(f"crop relMSE {row['crop_relmse_net']:.1e}", fontsize=8)
    for ax in axes.ravel():
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle('sky contact shadows at the column bases: signed relative error '
                 '(blue: too dark, red: too bright, +-30%)', fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


if __name__ == '__main__':
    main()
