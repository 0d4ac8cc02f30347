"""Memory per image sample: what stays resident between the stages, and the peak.

    python benchmarks/memory.py [--scene cornell_box] [--res 1024] [--spp 4]
    python benchmarks/memory.py --film 3840x2160     # in bands: the process's peak

Renders one band (``band_samples`` above the film's samples) and prints, at
the end of each stage, the process's resident memory after Dr.Jit's
allocator cache is released (``dr.flush_malloc_cache``: what live arrays
hold, not what the allocator keeps for reuse) and the high-water mark,
as bytes per sample above the memory before the render.  (The flushes
cost time: measure memory here, time elsewhere.)  With ``--film WxH`` the
scene's camera renders a film of that size in the plugin's default bands,
and the process's peak resident memory is printed.
"""

import argparse
import contextlib
import pathlib

import drjit as dr
import mitsuba as mi

ROOT = pathlib.Path(__file__).resolve().parents[1]


def status(key: str) -> int:
    """A /proc/self/status entry in bytes (VmRSS, VmHWM)."""
    with open('/proc/self/status') as f:
        for line in f:
            if line.startswith(key + ':'):
                return int(line.split()[1]) * 1024
    raise KeyError(key)


def main():
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--scene', default='cornell_box')
    p.add_argument('--res', type=int, default=1024)
    p.add_argument('--spp', type=int, default=4)
    p.add_argument('--aovs', default='')
    p.add_argument('--film', default=None, help='WxH: render that film in bands')
    args = p.parse_args()
    mi.set_variant('llvm_ad_rgb')
    import mi_splat  # noqa: F401
    from mi_splat import pipeline

    scene = mi.load_file(str(ROOT / 'scenes' / f'{args.scene}.xml'), res=args.res)
    if args.film:
        import resource
        import time
        w, h = (int(v) for v in args.film.split('x'))
        cam = scene.sensors()[0]
        sensor = mi.load_dict({
            'type': 'perspective', 'fov': float(mi.traverse(cam)['x_fov'][0]),
            'to_world': mi.ScalarTransform4f(cam.world_transform().matrix.numpy()[..., 0]),
            'film': {'type': 'hdrfilm', 'width': w, 'height': h, 'rfilter': {'type': 'box'}}})
        integ = mi.load_dict({'type': 'radiance_cache_splat'})
        t = time.perf_counter()
        mi.render(scene, sensor=sensor, integrator=integ, spp=args.spp).numpy()
        print(f'{args.scene} {w} x {h} x {args.spp} spp in {integ.stats["bands"]} bands: '
              f'{time.perf_counter() - t:.1f} s, {integ.stats["records"]} records, peak '
              f'{resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6:.2f} GB resident')
        return
    integ = mi.load_dict({'type': 'radiance_cache_splat', 'experimental': f'band_samples={1 << 31}',
                          'aovs': args.aovs})
    samples = args.res * args.res * args.spp
    dr.flush_malloc_cache()
    base = status('VmRSS')
    stage_end = pipeline.StageTimer.__call__

    @contextlib.contextmanager
    def measured(self, name):
        with stage_end(self, name):
            yield
        dr.flush_malloc_cache()
        print(f'after {name:10s} resident {(status("VmRSS") - base) / samples:6.1f} B/sample'
              f'   peak so far {(status("VmHWM") - base) / samples:6.1f} B/sample', flush=True)

    pipeline.StageTimer.__call__ = measured
    try:
        mi.render(scene, integrator=integ, spp=args.spp).numpy()
    finally:
        pipeline.StageTimer.__call__ = stage_end
    print(f'{args.scene} {args.res}^2 x {args.spp} spp = {samples} samples, one band; '
          f'peak {(status("VmHWM") - base) / samples:.1f} B/sample')


if __name__ == '__main__':
    main()
