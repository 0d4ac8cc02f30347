"""The error budget: where a render's error comes from, and its time.

A render's relMSE against the converged ``path`` reference is split into
five parts that add up to it exactly.  Each is *measured*: four renders
remove one source of error at a time, at the same image samples, and a part
is the drop in relMSE from one render to the next (a telescoping sum, so
the order of the steps is part of the definition):

=================  ==========================================================
part               the render that removes it (against the one before)
=================  ==========================================================
``direct``         the same records, the direct light with ``direct_factor``
                   x the emitter and BSDF samples (exact delta lights have
                   none to add): the noise of the direct light
``records``        the same records (positions, normals, radii: they cover
                   the same samples) recomputed with ``ray_factor`` x the
                   hemisphere rays, and traced glossy lobes with
                   ``direct_factor`` x their samples: the Monte Carlo noise
                   of the cached light
``edges``          ``edge_factor`` x the samples per pixel, with those
                   records (new samples no record covers get records of as
                   many rays): anti-aliasing at silhouettes and shadow edges
                   (what is left at the higher count stays in
                   ``interpolation``)
``interpolation``  what remains, less the reference's noise: the cache's
                   bias with near-noise-free records and direct light
``reference``      the reference's own noise, from its two independent halves
                   (:meth:`mi_splat.reference.Reference.noise`)
=================  ==========================================================

Parts can come out slightly negative where a source is below the noise of
the measurement.  ``seconds`` are the stage times of the measured render,
timed warm (after a first render that compiles the kernels), its kernels'
code generation and compilation (``jit``), and the first render's time and
compilation (``first_render``, ``first_render_jit``).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import mitsuba as mi
import numpy as np

from ..settings import split_experimental
from .metrics import relmse
from .timing import timed_render

PARTS = ('direct', 'records', 'edges', 'interpolation', 'reference')


@dataclass(frozen=True)
class BudgetSettings:
    direct_factor: int = 16      # x emitter, BSDF and trace samples
    ray_factor: int = 8          # x hemisphere rays per record
    edge_factor: int = 4         # x samples per pixel
    max_edge_samples: int = 1 << 25   # bound on the edge render's samples (memory)


@dataclass
class Budget:
    total: float                       # relMSE of the render
    parts: dict                        # PARTS -> relMSE, summing to total
    seconds: dict                      # stage times of the render
    steps: dict = field(default_factory=dict)   # relMSE of each controlled render
    info: dict = field(default_factory=dict)    # records, spp, factors used

    def to_dict(self) -> dict:
        return asdict(self)

    def table(self) -> str:
        lines = [f"{'part':<15}{'relMSE':>11}{'share':>8}"]
        for name in PARTS:
            v = self.parts[name]
            lines.append(f'{name:<15}{v:>11.3e}{v / self.total:>8.0%}')
        lines.append(f"{'total':<15}{self.total:>11.3e}")
        return '\n'.join(lines)


def _render(scene, params, spp, seed, cache=None):
    integ = mi.load_dict(split_experimental(params))
    if cache is not None:
        integ.use_cache(scene, *cache)
    img = np.array(mi.render(scene, integrator=integ, spp=spp, seed=seed))
    return img, integ


def measure(scene, params: dict, reference, spp: int, seed: int = 1,
            settings: BudgetSettings = BudgetSettings()) -> Budget:
    """The error budget of ``scene`` rendered with ``radiance_cache_splat``
    parameters ``params`` at ``spp`` samples per pixel, against
    ``reference`` (a :class:`mi_splat.reference.Reference` of the same
    size)."""
    params = {**params, 'type': 'radiance_cache_splat'}
    ref = reference.image
    # The render itself, timed warm
    integ = mi.load_dict(split_experimental(params))
    _, first = timed_render(scene, integ, spp, seed)
    first_jit = integ.stats['jit']
    integ.clear_cache()
    img0, secs = timed_render(scene, integ, spp, seed)
    stats = integ.stats
    e0 = relmse(img0, ref)

    f = settings.direct_factor
    conv = {**params, 'emitter_samples': integ.settings.emitter_samples * f,
            'bsdf_samples': integ.settings.bsdf_samples * f}
    img1, _ = _render(scene, conv, spp, seed, (integ.cache, integ.radiance_cache))
    e1 = relmse(img1, ref)

    rays = integ.strat.count * settings.ray_factor
    rich = integ.recompute_records(scene, rays, seed)
    conv = {**conv, 'hemisphere_samples': rays, 'trace_samples': integ.settings.trace_samples * f}
    img2, _ = _render(scene, conv, spp, seed, rich)
    e2 = relmse(img2, ref)

    film = scene.sensors()[0].film()
    pixels = int(film.crop_size()[0]) * int(film.crop_size()[1])
    edge_spp = max(spp, min(spp * settings.edge_factor, settings.max_edge_samples // pixels))
    img3, _ = _render(scene, conv, edge_spp, seed, rich)
    e3 = relmse(img3, ref)

    noise = reference.noise()
    parts = {'direct': e0 - e1, 'records': e1 - e2, 'edges': e2 - e3,
             'interpolation': e3 - noise, 'reference': noise}
    jit = stats['jit']
    return Budget(
        total=e0, parts=parts, seconds={
            **stats['seconds'], 'render': secs,
            # the kernels' code generation and compilation in the measured
            # render, and the first render in this process (which compiles)
            'jit': jit['codegen_s'] + jit['backend_s'], 'first_render': first,
            'first_render_jit': first_jit['codegen_s'] + first_jit['backend_s']},
        steps={'render': e0, 'converged_direct': e1, 'converged_records': e2,
               'edges': e3},
        info={'records': stats['records'], 'radiance_records': stats['radiance_records'],
              'spp': spp, 'edge_spp': edge_spp, 'hemisphere_samples': integ.strat.count,
              'converged_rays': rays, 'direct_factor': f, 'reference_spp': reference.spp,
              'lights': stats['lights']})
