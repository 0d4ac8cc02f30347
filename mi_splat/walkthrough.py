"""Progressive rendering and walkthroughs (paper, Section 6.2).

Records do not depend on the viewpoint, so a walkthrough renders a sequence
of camera poses with one persistent cache and adds at most a fixed number of
new records per frame (100 by default, as in the paper): the user moves while
the global illumination fills in.  Every frame is Algorithm 2 with a budget
(:meth:`RadianceCacheSplatIntegrator.render_frame`); samples that no record
covers yet get the hole-filling estimate documented there, and the image
converges to the full-cache image as records arrive.

Camera paths are small JSON files::

    {"fps": 10, "fov": 70,
     "poses": [{"time": 0, "origin": [-12, 2, 0], "target": [10, 5, 0], "up": [0, 1, 0]},
               {"time": 2, "origin": [-4, 2, 1], "target": [10, 4, -2]}, ...]}

Between poses, origin and target follow Catmull-Rom (cubic Hermite) splines
in time (C1, through every pose); ``up`` is interpolated linearly
and renormalised (it defaults to the previous pose's).  ``fov`` (degrees,
optional) is held for the whole path.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field

import drjit as dr
import mitsuba as mi
import numpy as np


@dataclass
class Pose:
    time: float
    origin: np.ndarray
    target: np.ndarray
    up: np.ndarray


class CameraPath:
    """Keyframed look-at poses, interpolated smoothly in time."""

    def __init__(self, poses: list, fps: float = 10.0, fov: float | None = None):
        if len(poses) < 1:
            raise ValueError('CameraPath: at least one pose is needed')
        poses = sorted(poses, key=lambda p: p.time)
        times = [p.time for p in poses]
        if len(set(times)) != len(times):
            raise ValueError('CameraPath: two poses share a time')
        for p in poses:
            if np.linalg.norm(p.target - p.origin) == 0:
                raise ValueError(f'CameraPath: pose at t={p.time} looks at its own origin')
        if not fps > 0:
            raise ValueError(f'CameraPath: fps must be > 0, got {fps}')
        self.poses, self.fps, self.fov = poses, float(fps), fov

    @classmethod
    def from_dict(cls, d: dict) -> 'CameraPath':
        poses, up = [], [0.0, 1.0, 0.0]
        for i, p in enumerate(d.get('poses', [])):
            try:
                up = p.get('up', up)
                poses.append(Pose(float(p['time']), np.array(p['origin'], float),
                                  np.array(p['target'], float), np.array(up, float)))
            except (KeyError, TypeError, ValueError) as e:
                raise ValueError(f'CameraPath: pose {i} needs numeric "time", "origin", '
                                 f'"target" (and optional "up"): {e}') from None
            if any(v.shape != (3,) for v in (poses[-1].origin, poses[-1].target, poses[-1].up)):
                raise ValueError(f'CameraPath: pose {i}: origin, target and up are 3-vectors')
        return cls(poses, fps=float(d.get('fps', 10.0)), fov=d.get('fov'))

    def to_dict(self) -> dict:
        """The path as :meth:`from_dict` reads it (JSON, picklable)."""
        d = {'fps': self.fps, 'poses': [
            {'time': p.time, 'origin': p.origin.tolist(), 'target': p.target.tolist(),
             'up': p.up.tolist()} for p in self.poses]}
        return d if self.fov is None else {**d, 'fov': self.fov}

    @classmethod
    def load(cls, path) -> 'CameraPath':
        with open(path) as f:
            return cls.from_dict(json.load(f))

    @property
    def duration(self) -> float:
        return self.poses[-1].time - self.poses[0].time

    def times(self, fps: float | None = None) -> np.ndarray:
        """Frame times from the first pose to the last at ``fps``."""
        n = int(round(self.duration * (fps or self.fps))) + 1
        return np.linspace(self.poses[0].time, self.poses[-1].time, max(n, 1))

    def at(self, t: float) -> Pose:
        """The pose at time ``t`` (clamped to the path)."""
        P = self.poses
        if len(P) == 1 or t <= P[0].time:
            return P[0]
        if t >= P[-1].time:
            return P[-1]
        i = int(np.searchsorted([p.time for p in P], t, side='right')) - 1
        a, b = P[i], P[i + 1]
        u = (t - a.time) / (b.time - a.time)
        prev = P[i - 1] if i > 0 else a
        nxt = P[i + 2] if i + 2 < len(P) else b

        def spline(get):
            # Uniform Catmull-Rom with tangents scaled to the time steps
            p0, p1, p2, p3 = get(prev), get(a), get(b), get(nxt)
            dt = b.time - a.time
            m1 = (p2 - p0) / max(b.time - prev.time, 1e-12) * dt
            m2 = (p3 - p1) / max(nxt.time - a.time, 1e-12) * dt
            h = [2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u, -2 * u**3 + 3 * u**2, u**3 - u**2]
            return h[0] * p1 + h[1] * m1 + h[2] * p2 + h[3] * m2
        up = (1 - u) * a.up + u * b.up
        return Pose(t, spline(lambda p: p.origin), spline(lambda p: p.target),
                    up / max(np.linalg.norm(up), 1e-12))

    def to_world(self, t: float) -> mi.ScalarTransform4f:
        p = self.at(t)
        return mi.ScalarTransform4f().look_at(origin=[float(v) for v in p.origin],
                                              target=[float(v) for v in p.target],
                                              up=[float(v) for v in p.up])


@dataclass
class Frame:
    """One rendered frame: its time, layers (NumPy) and stats."""
    time: float
    rgb: np.ndarray
    indirect: np.ndarray
    stats: dict = field(default_factory=dict)


def set_pose(sensor: mi.Sensor, path: CameraPath, t: float, params=None):
    """Move ``sensor`` to the path's pose at time ``t`` (through
    ``mi.traverse``, so compiled kernels are reused)."""
    params = params if params is not None else mi.traverse(sensor)
    params['to_world'] = path.to_world(t)
    if path.fov is not None and 'x_fov' in params:
        params['x_fov'] = float(path.fov)
    params.update()
    return params


class Walkthrough:
    """Render a camera path progressively with one persistent cache.

    ``integrator`` is a ``radiance_cache_splat`` instance (default: the
    scene's own integrator); its cache persists across frames.  Every frame
    uses the same ``seed`` (a fixed sample pattern, so a still camera gives
    a still image) and adds at most ``max_new_records`` records (irradiance
    and radiance together).
    """

    def __init__(self, scene: mi.Scene, path: CameraPath, integrator=None,
                 max_new_records: int = 100, spp: int = 1, seed: int = 0, sensor: int = 0):
        integrator = integrator if integrator is not None else scene.integrator()
        if not hasattr(integrator, 'render_frame'):
            raise TypeError('Walkthrough: the integrator must be radiance_cache_splat')
        if int(max_new_records) < 0:
            raise ValueError(f'Walkthrough: max_new_records must be >= 0, got {max_new_records}')
        self.scene, self.path, self.integrator = scene, path, integrator
        self.max_new_records, self.spp, self.seed = int(max_new_records), int(spp), int(seed)
        self.sensor = scene.sensors()[sensor]
        self.params = mi.traverse(self.sensor)

    def frame(self, t: float) -> Frame:
        """Move the camera to time ``t`` and render one progressive frame."""
        set_pose(self.sensor, self.path, t, self.params)
        t0 = time.perf_counter()
        layers = self.integrator.render_frame(self.scene, self.sensor, seed=self.seed,
                                              spp=self.spp,
                                              max_new_records=self.max_new_records)
        seconds = time.perf_counter() - t0
        st = self.integrator.stats
        stats = {'time': float(t), 'seconds': seconds, 'new_records': st['new_records']
                 + st['new_radiance_records'], 'records': st['records'] + st['radiance_records'],
                 'covered': st['covered'], 'stage_seconds': dict(st['seconds'])}
        return Frame(float(t), layers['rgb'], layers['indirect'], stats)

    def run(self, times=None, progress: bool = False):
        """Render every frame time (default: the path at its fps); yields frames."""
        from .progress import progress as bar
        times = self.path.times() if times is None else times
        for t in bar(times, desc='walkthrough', enabled=progress, total=len(times)):
            yield self.frame(t)


# =============================================================================
#        Animations: the cache built once, the frames rendered from it
# =============================================================================

@dataclass
class Animation:
    """Frames rendered from a frozen cache (:func:`animation`)."""
    frames: list                # Frame per time, in order
    key_frames: int             # poses the cache was built over
    records: int                # irradiance and radiance records in the cache
    cache_files: tuple          # the cache as saved (RecordCache / RadianceCache .npz)
    seconds: dict               # 'cache' (built here), 'frames' (the frame tasks, wall)


def build_cache(scene: mi.Scene, path: CameraPath, integrator, spp: int = 1, seed: int = 0,
                sensor: int = 0) -> int:
    """The records of every pose of ``path`` (its key frames), placed as a
    full render of each places them (no record budget); the integrator's
    caches keep them.  Returns the record count."""
    sensor = scene.sensors()[sensor]
    params = mi.traverse(sensor)
    for pose in path.poses:
        set_pose(sensor, path, pose.time, params)
        integrator.render_layers(scene, sensor, seed=seed, spp=spp, names=('rgb',))
    return len(integrator.cache) + len(integrator.radiance_cache)


def _frames_task(scene_name: str, res, integrator_params: dict, cache_files, path: dict,
                 times, spp: int, seed: int, variant: str) -> list:
    """Frames at ``times`` from the saved cache, no record added: in this
    process or on a cluster worker."""
    from .cluster import setup_worker, worker_scene
    from .records import RadianceCache, RecordCache
    setup_worker(variant)
    scene = worker_scene(scene_name, res)
    integrator = mi.load_dict(integrator_params)
    integrator.use_cache(scene, RecordCache.load(cache_files[0]),
                         RadianceCache.load(cache_files[1]))
    walk = Walkthrough(scene, CameraPath.from_dict(path), integrator, max_new_records=0,
                       spp=spp, seed=seed)
    return list(walk.run(times))


def animation(scene_name, path: CameraPath, out_dir, res: int | None = None,
              integrator_params: dict | None = None, spp: int = 1, seed: int = 0,
              times=None, frames_per_task: int = 8, cluster: str | None = None,
              show_progress: bool = True, scene: mi.Scene | None = None) -> Animation:
    """A camera path rendered from one frozen cache: the cache is built here
    over the path's key frames (:func:`build_cache`), saved into ``out_dir``
    in the project's cache format (``.npz``: a shared file system on a
    cluster), and every frame is rendered from it with no new record, in
    this process or, chunks of ``frames_per_task`` frames a task, across
    ``cluster`` (:mod:`mi_splat.cluster`).  A frame does not depend on the
    frames before it, so it is the same on any worker (to the rounding of
    the splat's atomic sums).  ``integrator_params``: a
    ``radiance_cache_splat`` dict (default: the scene's own integrator's
    parameters).  The scene is named by file or function
    (:mod:`mi_splat.named`); ``scene``: the scene that name loads, where the
    caller has it loaded already (it builds the cache, and serves the frames
    rendered in this process)."""
    import pathlib

    from . import named
    from .cluster import client, map_tasks, worker_scene
    from .reference import load_scene
    name = named.travelling(scene_name, 'animation')
    if int(frames_per_task) < 1:
        raise ValueError(f'animation: frames_per_task must be >= 1, got {frames_per_task}')
    times = [float(t) for t in (path.times() if times is None else times)]
    scene = scene if scene is not None else load_scene(name, res)
    if integrator_params is None:
        own = scene.integrator()
        if not hasattr(own, 'parameters'):
            raise TypeError('animation: the scene names no radiance_cache_splat integrator '
                            '(give integrator_params)')
        integrator_params = {'type': 'radiance_cache_splat', **own.parameters()}
    integrator = mi.load_dict(integrator_params)
    if not hasattr(integrator, 'render_frame'):
        raise TypeError('animation: integrator_params must name radiance_cache_splat')
    t0 = time.perf_counter()
    key_frames = len(path.poses)
    records = build_cache(scene, path, integrator, spp, seed)
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = (str((out / 'irradiance_records.npz').resolve()),
             str((out / 'radiance_records.npz').resolve()))
    integrator.cache.save(files[0])
    integrator.radiance_cache.save(files[1])
    built = time.perf_counter() - t0
    if cluster is None:
        worker_scene(name, res, scene)      # (the frames here render this scene)
    del scene, integrator
    chunks = [times[i:i + frames_per_task] for i in range(0, len(times), frames_per_task)]
    tasks = [(name, res, integrator_params, files, path.to_dict(), chunk, spp, seed,
              mi.variant()) for chunk in chunks]
    frames = [None] * len(chunks)
    t0 = time.perf_counter()
    with client(cluster) as c:
        for i, part in map_tasks(c, _frames_task, tasks, 'frames', show_progress):
            frames[i] = part
    return Animation([f for part in frames for f in part], key_frames, records, files,
                     {'cache': built, 'frames': time.perf_counter() - t0})


def flicker(frames: list) -> float:
    """Mean absolute frame-to-frame change of ``frames`` (H, W, C arrays),
    relative to their mean: ``mean_t mean_px |I_t - I_t-1| / mean I``."""
    if len(frames) < 2:
        return 0.0
    diffs = [np.mean(np.abs(b - a)) for a, b in zip(frames, frames[1:])]
    return float(np.mean(diffs) / max(np.mean([np.mean(f) for f in frames]), 1e-30))


def downsample(img: np.ndarray, width: int) -> np.ndarray:
    """Box-filter an (H, W, C) image to ``width`` pixels across (W a multiple
    of ``width``), keeping the aspect (the height as :func:`small_sensor` makes it)."""
    h, w, c = img.shape
    f = w // width
    rows = max(1, round(width * h / w))
    return img[:rows * f, :width * f].reshape(rows, f, width, f, c).mean(axis=(1, 3))


def small_sensor(sensor: mi.Sensor, width: int) -> mi.Sensor:
    """A perspective sensor like ``sensor`` (field of view, clip planes, pose)
    with a ``width``-pixel film of the same aspect and a box filter: for
    cheap converged references of walkthrough frames."""
    params = mi.traverse(sensor)
    w, h = [int(v) for v in sensor.film().size()]
    return mi.load_dict({
        'type': 'perspective', 'fov': float(params['x_fov'][0]), 'fov_axis': 'x',
        'near_clip': float(params['near_clip']), 'far_clip': float(params['far_clip']),
        'to_world': mi.ScalarTransform4f(
            np.array(params['to_world'].matrix.numpy()).reshape(4, 4)),
        'film': {'type': 'hdrfilm', 'width': width, 'height': max(1, round(width * h / w)),
                 'rfilter': {'type': 'box'}, 'pixel_format': 'rgb'}})


def path_flicker(scene: mi.Scene, path: CameraPath, times, spp: int, width: int,
                 sensor: int = 0, show_progress: bool = True) -> float:
    """:func:`flicker` of converged ``path`` renders of the first indirect
    bounce (:func:`path_indirect`) at the given frame times, on a
    ``width``-pixel copy of the scene's sensor (:func:`small_sensor`)."""
    from .progress import progress
    small = small_sensor(scene.sensors()[sensor], width)
    frames = []
    for t in progress(times, desc='path reference', enabled=show_progress, total=len(times)):
        set_pose(small, path, t)
        frames.append(path_indirect(scene, small, spp))
    return flicker(frames)


def path_indirect(scene: mi.Scene, sensor, spp: int, seed: int = 0) -> np.ndarray:
    """The first indirect bounce by path tracing: ``path`` at max_depth 3
    minus ``path`` at max_depth 2, each at ``spp`` (the difference carries
    both renders' noise)."""
    full = mi.load_dict({'type': 'path', 'max_depth': 3})
    direct = mi.load_dict({'type': 'path', 'max_depth': 2})
    a = np.array(mi.render(scene, sensor=sensor, integrator=full, spp=spp, seed=seed))
    b = np.array(mi.render(scene, sensor=sensor, integrator=direct, spp=spp, seed=seed))
    dr.sync_thread()
    return a - b
