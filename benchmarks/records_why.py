"""Why so many records: where they go and what bounds them.

    python benchmarks/records_why.py [--scene sponza_sun_sky] [--res 512] [--accuracy 0.1]

Renders the scene at the defaults and reports: the records, how many the
screen-space bounds on their radii clamped, the histogram of their splat
radii in pixels, how many sit at silhouettes (a depth or normal break in
their pixel's 3 x 3 neighbourhood) and on open surfaces, what the paper's
rasterized hemisphere would make of R_k and how elongated elliptical
footprints would be (:func:`hemisphere_estimates`); then the record
count, time and error (relMSE less the reference's noise) against spp and
against min_radius.  Writes docs/charts/<scene>_radii.png and
benchmarks/results/records_why_<scene>_<res>.json.
"""

import argparse
import json
import pathlib

import mitsuba as mi
import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
GRAZING = 0.2     # the rasterized hemisphere's missing grazing part (cosine-weighted)
NEAR = (0.0, 0.005, 0.02)   # near planes, fractions of the scene's bounding-box diagonal


def hemisphere_estimates(scene, integ, records, count=4096, seed=7):
    """From our own rays at (up to ``count`` of) the records' points: the
    harmonic-mean distance R as we compute it; R as the paper's 64 x 64
    rasterized hemisphere would see it (no grazing 20% of the cosine-weighted
    hemisphere, nothing nearer than a near plane); and how elongated an
    elliptical footprint would be: the eigenvalues l1 >= l2 of the tangent
    tensor T = (2 / S) sum_j t_j t_j^T / r_j (t_j the unit tangent part of
    ray j; trace T = 2 / R), whose ellipse (axes 1 / l1, 1 / l2) covers
    (l1 + l2)^2 / (4 l1 l2) times the disc of radius R: about that many times
    fewer records on open surfaces at the same error along each axis.  Rays
    through cell centres (no jitter)."""
    import drjit as dr
    from mi_splat.hemisphere import RecordPoints, trace

    rec = records.to_numpy()
    K = len(rec['R'])
    pick = np.random.default_rng(seed).choice(K, size=min(count, K), replace=False)
    P = mi.Point3f(*[mi.Float(rec['p'][pick, i]) for i in range(3)])
    Nrm = mi.Vector3f(*[mi.Float(rec['n'][pick, i]) for i in range(3)])
    points = RecordPoints(P, Nrm, Nrm, mi.Float(np.ones(len(pick), np.float32)))
    rs = integ.record_settings
    M, N = rs.strat.M, rs.strat.N
    _, r, _ = trace(scene, integ.routing, points, rs, seed,
                    lambda lane, cell: mi.Point2f(0.5, 0.5), None)
    r = np.array(r).reshape(len(pick), M, N)
    inv = np.where(np.isfinite(r), 1.0 / np.maximum(r, 1e-9), 0.0)
    S = M * N
    R_ours = S / inv.sum((1, 2))
    diag = float(dr.norm(scene.bbox().extents()))
    rings = np.arange(M) < round((1.0 - GRAZING) * M)
    paper = {}
    for near in NEAR:
        seen = inv * (r >= near * diag) * rings[None, :, None]
        R_p = rings.sum() * N / seen.sum((1, 2))
        ratio = R_p / R_ours
        paper[str(near)] = {'R_ratio_median': float(np.median(ratio)),
                            'R_ratio_quartiles': [float(np.percentile(ratio, q)) for q in (25, 75)],
                            # records on open surfaces go as 1 / R^2
                            'records_factor': float(np.mean(1.0 / np.square(ratio)))}
    phi = 2.0 * np.pi * (np.arange(N) + 0.5) / N
    c, s_ = np.cos(phi), np.sin(phi)
    w = inv.sum(1)                                  # per azimuth column: sum of 1 / r
    T = (2.0 / S) * np.stack([(w * c * c).sum(1), (w * c * s_).sum(1), (w * s_ * s_).sum(1)], 1)
    tr, det = T[:, 0] + T[:, 2], T[:, 0] * T[:, 2] - T[:, 1] ** 2
    disc = np.sqrt(np.maximum(tr * tr / 4.0 - det, 0.0))
    l1, l2 = tr / 2.0 + disc, np.maximum(tr / 2.0 - disc, 1e-12)
    ok = tr > 0
    gain = np.square(l1 + l2) / (4.0 * l1 * l2)
    return {'records_sampled': int(len(pick)), 'near_of_diagonal': list(NEAR),
            'paper_hemisphere': paper,
            'ellipse': {'axis_ratio_median': float(np.median((l1 / l2)[ok])),
                        'axis_ratio_quartiles': [float(np.percentile((l1 / l2)[ok], q))
                                                 for q in (25, 75, 90)],
                        'area_gain_median': float(np.median(gain[ok])),
                        'area_gain_mean_capped4': float(np.mean(np.minimum(gain[ok], 4.0)))}}


def main():
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--scene', default='sponza_sun_sky')
    p.add_argument('--res', type=int, default=512)
    p.add_argument('--accuracy', type=float, default=0.1)
    p.add_argument('--ref-spp', type=int, default=4096)
    args = p.parse_args()
    mi.set_variant('llvm_ad_rgb')
    import mi_splat  # noqa: F401
    from mi_splat import gbuffer, splat
    from mi_splat.evaluation.metrics import relmse
    from mi_splat.evaluation.timing import timed_render
    from mi_splat.gbuffer import SampleGrid
    from mi_splat.reference import reference
    from mi_splat.settings import split_experimental

    scene_file = ROOT / 'scenes' / f'{args.scene}.xml'
    ref = reference(scene_file, args.res, spp=args.ref_spp)
    scene = mi.load_file(str(scene_file), res=args.res)
    sensor = scene.sensors()[0]

    def run(spp=4, **kw):
        integ = mi.load_dict({'type': 'radiance_cache_splat', 'accuracy': args.accuracy,
                              **split_experimental(kw)})
        timed_render(scene, integ, spp, 0)
        integ.clear_cache()
        img, secs = timed_render(scene, integ, spp, 1)
        return integ, {'records': integ.stats['records'], 'seconds': round(secs, 2),
                       'relmse_net': relmse(img, ref.image) - ref.noise(),
                       'clamped_min': integ.stats['clamped']['irradiance']['min'],
                       'clamped_max': integ.stats['clamped']['irradiance']['max']}

    integ, base = run()
    records = integ.cache.records
    grid = SampleGrid.centres(sensor.film())
    # splat radius a R_k in pixels at the record's distance (perspective camera)
    rec = records.to_numpy()
    origin = np.array(sensor.world_transform().translation()).ravel()
    dist = np.linalg.norm(rec['p'] - origin, axis=1)
    fov = float(mi.traverse(sensor)['x_fov'][0])
    pixel = dist * 2.0 * np.tan(np.radians(fov) / 2.0) / grid.width
    radius_px = args.accuracy * rec['R'] / pixel

    # silhouettes: a depth (> 10%) or normal (> 30 degrees) break around the record's pixel
    gb = gbuffer.build(scene, sensor, None, grid, centered=True, rays=True)
    W, H = grid.width, grid.height
    depth = np.where(np.array(gb.hit), np.linalg.norm(np.array(gb.p).T - np.array(gb.o).T,
                                                       axis=1), np.inf).reshape(H, W)
    nrm = np.array(gb.n).T.reshape(H, W, 3)
    uv, front = splat.project(sensor, records.p)
    uv = np.array(uv).T
    px = np.clip(np.floor(uv[:, 0]).astype(int), 1, W - 2)
    py = np.clip(np.floor(uv[:, 1]).astype(int), 1, H - 2)
    edge = np.zeros(len(px), bool)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            d0, d1 = depth[py, px], depth[py + dy, px + dx]
            with np.errstate(invalid='ignore', divide='ignore'):
                edge |= ~np.isfinite(d1) | (np.abs(d1 - d0) > 0.1 * d0)
            edge |= np.sum(nrm[py, px] * nrm[py + dy, px + dx], -1) < np.cos(np.radians(30))
    seen = np.array(front, bool) & (uv[:, 0] >= 0) & (uv[:, 0] < W) & (uv[:, 1] >= 0) \
        & (uv[:, 1] < H)
    base.update({'at_silhouettes': int(np.sum(edge & seen)), 'open': int(np.sum(~edge & seen)),
                 'radius_px_median': float(np.nanmedian(radius_px)),
                 'radius_px_quartiles': [float(np.nanpercentile(radius_px, q)) for q in (25, 75)]})
    print('defaults', json.dumps(base))
    base['hemisphere'] = hemisphere_estimates(scene, integ, records)
    print('hemisphere', json.dumps(base['hemisphere']))
    rows = {'defaults': base, 'spp': {}, 'min_radius': {}}
    for spp in (1, 4, 16):
        rows['spp'][spp] = run(spp=spp)[1]
        print('spp', spp, json.dumps(rows['spp'][spp]))
    for mr in (1.0, 2.0, 4.0, 8.0):
        rows['min_radius'][mr] = run(min_radius=mr)[1]
        print('min_radius', mr, json.dumps(rows['min_radius'][mr]))

    out = ROOT / 'benchmarks' / 'results' / f'records_why_{args.scene}_{args.res}.json'
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(rows, indent=2))
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 3.4))
    bins = np.logspace(np.log10(1.0), np.log10(80.0), 40)
    ax.hist(radius_px[np.isfinite(radius_px)], bins=bins, color='tab:blue')
    ax.set_xscale('log')
    ax.set_xlabel('splat radius a R_k (pixels at the record\'s distance)')
    ax.set_ylabel('records')
    ax.set_title(f'{args.scene} {args.res}^2, a = {args.accuracy}: {base["records"]} records, '
                 f'{base["clamped_min"]} at the minimum radius', fontsize=8)
    fig.tight_layout()
    fig.savefig(ROOT / 'docs' / 'charts' / f'{args.scene}_radii.png', dpi=110)
    print(f'wrote {out.relative_to(ROOT)} and docs/charts/{args.scene}_radii.png')


if __name__ == '__main__':
    main()
