"""Camera rays and projections whose film numbers are kernel inputs.

Mitsuba's ``perspective`` camera bakes the film's size into the kernels
that call it: ``sample_ray_differential`` scales the principal point offset
by ``film.size() / film.crop_size()`` and ``sample_direction`` multiplies by
the crop size, both as literals, so every kernel that casts camera rays or
projects points (the G-buffer, the direct light, the records' boxes) is
compiled anew for every film size (``thinlens`` projects the same way).
:class:`Camera` evaluates those numbers once per film, with Mitsuba's own
functions (``mi.perspective_projection`` with the sensor's parameters:
the same float operations, so the same bits), and replays the sensor's
arithmetic on them as kernel inputs: the rays are bit for bit Mitsuba's
(``tests/test_jit.py``), and a new resolution compiles one small kernel
(these numbers) instead of every camera kernel.  Other sensors are called
as they are (the orthographic camera has no such literal; its projection
is an affine map fitted to three of its rays).
"""

from __future__ import annotations

import drjit as dr
import mitsuba as mi
import numpy as np

from . import jit

_NUMBERS = {}         # (film, projection) -> the camera's numbers (NumPy)
_NUMBERS_KEPT = 64
_PROJECTIVE = ('PerspectiveCamera', 'ThinLensCamera')


class Camera:
    """What a render needs of its sensor: :meth:`rays` (ray differentials
    of film sample positions) and :meth:`project` (film positions of world
    points), with the film's numbers as kernel inputs (made fresh for each
    render, from numbers computed once per film and projection:
    :meth:`of`)."""

    def __init__(self, sensor: mi.Sensor, numbers: dict):
        self.sensor = sensor
        self.kind = sensor.class_name()
        self.numbers = {'near': numbers['near'], 'far': numbers['far'], **{
            f'{k}{i}': float(x) for k in ('M', 'Mi', 'dx', 'dy', 'sppo', 'res', 'lens')
            for i, x in enumerate(numbers.get(k, ()))}}

    def _inputs(self):
        """The numbers as kernel inputs, made at each use (see
        :attr:`mi_splat.splat.Weighting.dev`)."""
        v = jit.values(mi.Float, **self.numbers)
        out = {'near': v.near, 'far': v.far}
        if self.kind in _PROJECTIVE:
            g = lambda k, m: [getattr(v, f'{k}{i}') for i in range(m)]  # noqa: E731
            M, Mi = mi.Matrix4f(*g('M', 16)), mi.Matrix4f(*g('Mi', 16))
            # sample -> camera (Mi: its inverse transpose), and camera -> sample
            out['M'] = mi.ProjectiveTransform4f(M, Mi)
            out['Minv'] = out['M'].inverse()
            out['dx'], out['dy'] = mi.Vector3f(*g('dx', 3)), mi.Vector3f(*g('dy', 3))
            out['sppo'], out['res'] = mi.Vector2f(*g('sppo', 2)), mi.Vector2f(*g('res', 2))
            if self.kind == 'ThinLensCamera':
                out['aperture'], out['focus'] = g('lens', 2)
        return out

    @staticmethod
    def of(sensor: mi.Sensor) -> 'Camera':
        """The camera of ``sensor`` as it is now (its numbers computed again
        when its film or projection changed: a new film size, ``mi.traverse``
        edits), one per render (:class:`mi_splat.jit.Frame`)."""
        cache = jit.frame_cache()
        if cache is not None and ('camera', id(sensor)) in cache:
            return cache[('camera', id(sensor))]          # (a render's sensor is fixed)
        film = sensor.film()
        # (the numbers depend on these alone: no sensor is kept)
        key = (tuple(film.size()), tuple(film.crop_size()), tuple(film.crop_offset()),
               sensor.class_name())
        if hasattr(sensor, 'near_clip'):
            key += (float(sensor.near_clip()), float(sensor.far_clip()))
        if sensor.class_name() in _PROJECTIVE:
            params = mi.traverse(sensor)
            key += tuple(float(np.array(params[k]).ravel()[0]) for k in params.keys()
                         if k in ('x_fov', 'near_clip', 'far_clip', 'principal_point_offset_x',
                                  'principal_point_offset_y', 'aperture_radius',
                                  'focus_distance'))
        numbers = _NUMBERS.get(key)
        if numbers is None:
            numbers = _NUMBERS[key] = _numbers(sensor)
            if len(_NUMBERS) > _NUMBERS_KEPT:
                _NUMBERS.pop(next(iter(_NUMBERS)))
        cam = Camera(sensor, numbers)
        if cache is not None:
            cache[('camera', id(sensor))] = cam
        return cam

    # ------------------------------------------------------------------
    def rays(self, sample2: mi.Point2f, aperture: mi.Point2f):
        """``sensor.sample_ray_differential(shutter_open, 0, sample2,
        aperture)``: the ray differentials and the sensor's weights."""
        s = self.sensor
        if self.kind != 'PerspectiveCamera':
            return s.sample_ray_differential(time=s.shutter_open(), sample1=0.0,
                                             sample2=sample2, sample3=aperture)
        # (perspective.cpp, sample_ray_differential)
        c = self._inputs()
        near_p = c['M'] @ mi.Point3f(sample2.x + c['sppo'].x, sample2.y + c['sppo'].y, 0.0)
        d = dr.normalize(mi.Vector3f(near_p))
        T = s.world_transform()
        ray = dr.zeros(mi.RayDifferential3f, dr.width(sample2))
        ray.time = mi.Float(s.shutter_open())
        o = T.translation()
        ray.d = T @ d
        inv_z = dr.rcp(d.z)
        near_t, far_t = c['near'] * inv_z, c['far'] * inv_z
        ray.o = mi.Point3f(o + ray.d * near_t)
        ray.maxt = far_t - near_t
        ray.o_x = ray.o_y = ray.o
        ray.d_x = T @ dr.normalize(mi.Vector3f(near_p) + c['dx'])
        ray.d_y = T @ dr.normalize(mi.Vector3f(near_p) + c['dy'])
        ray.has_differentials = True
        return ray, mi.Color3f(1.0)

    def project(self, p: mi.Point3f):
        """Film position of points ``p`` in pixels relative to the crop
        window (``sample_direction``'s ``uv`` at the aperture's centre), and
        whether each lies in front of the near plane (the projection
        mirrors points behind the camera instead of rejecting them)."""
        return self.projector()(p)

    def projector(self):
        """:meth:`project` as a function, its inputs made once (for
        projecting several sets of points in one kernel)."""
        c = self._inputs()
        return lambda p: self._project(p, c)

    def _project(self, p, c):
        s = self.sensor
        T = s.world_transform()
        local = T.inverse() @ p
        in_front = local.z > c['near']
        if self.kind == 'OrthographicCamera':
            return _parallel_projection(s)(local), in_front
        if self.kind == 'PerspectiveCamera':
            scr = c['Minv'] @ mi.Point3f(local)
            uv = mi.Point2f(scr.x - c['sppo'].x, scr.y - c['sppo'].y)
            return uv * c['res'], in_front
        if self.kind == 'ThinLensCamera':
            # (thinlens.cpp, sample_direction with the aperture's centre)
            ref = mi.Vector3f(local)
            local_d = ref * dr.rcp(dr.norm(ref))
            scr = c['Minv'] @ mi.Point3f(local_d * (c['focus'] * dr.rcp(local_d.z)))
            return mi.Point2f(scr.x, scr.y) * c['res'], in_front
        it = dr.zeros(mi.Interaction3f, dr.width(p))
        it.p = p
        ds, _ = s.sample_direction(it, mi.Point2f(0.5))
        return ds.uv, in_front


def _numbers(sensor: mi.Sensor) -> dict:
    """The numbers of :class:`Camera`, computed by Mitsuba's own functions
    on width-1 arrays (the float operations of the sensor's
    ``update_camera_transforms``: the same bits) and read back once."""
    film = sensor.film()
    out = {'near': 0.0, 'far': 0.0}
    if hasattr(sensor, 'near_clip'):
        out['near'], out['far'] = float(sensor.near_clip()), float(sensor.far_clip())
    if sensor.class_name() not in _PROJECTIVE:
        return out
    size, crop = film.size(), film.crop_size()
    params = mi.traverse(sensor)
    to_sample = mi.perspective_projection(size, crop, film.crop_offset(),
                                          mi.Float(params['x_fov']),
                                          mi.Float(out['near']), mi.Float(out['far']))
    M = to_sample.inverse()
    dx = M @ mi.Point3f(1.0 / float(crop[0]), 0.0, 0.0) - M @ mi.Point3f(0.0)
    dy = M @ mi.Point3f(0.0, 1.0 / float(crop[1]), 0.0) - M @ mi.Point3f(0.0)
    if sensor.class_name() == 'PerspectiveCamera':
        ppo = mi.Vector2f(mi.Float(params['principal_point_offset_x']),
                          mi.Float(params['principal_point_offset_y']))
        sppo = mi.Vector2f(float(size[0]), float(size[1])) * ppo / \
            mi.Vector2f(float(crop[0]), float(crop[1]))
    else:
        sppo = mi.Vector2f(0.0)
        out['lens'] = [float(np.array(params[k]).ravel()[0])
                       for k in ('aperture_radius', 'focus_distance')]
    dr.eval(M.matrix, M.inverse_transpose, dx, dy, sppo)       # (one kernel)
    flat = lambda x: jit.read(x).astype(np.float32).ravel()  # noqa: E731
    out.update(M=flat(M.matrix), Mi=flat(M.inverse_transpose), dx=flat(dx), dy=flat(dy),
               sppo=flat(sppo), res=np.array([float(crop[0]), float(crop[1])], np.float32))
    return out


def _parallel_projection(sensor: mi.Sensor):
    """The film position (pixels, relative to the crop window) of a
    camera-space point for a parallel projection, from the origins of three
    of the sensor's own rays (sample positions (0, 0), (1, 0), (0, 1))."""
    to_camera = sensor.world_transform().inverse()
    origins = []
    for u in ((0.0, 0.0), (1.0, 0.0), (0.0, 1.0)):
        ray, _ = sensor.sample_ray(0.0, 0.0, mi.ScalarPoint2f(*u), mi.ScalarPoint2f(0.5))
        o = to_camera @ ray.o
        origins.append(np.array([o[0], o[1]], np.float64).ravel())
    M = np.linalg.inv(np.stack([origins[1] - origins[0], origins[2] - origins[0]], 1))
    size = [float(v) for v in sensor.film().crop_size()]
    o0 = origins[0]
    v = jit.values(mi.Float, ox=o0[0], oy=o0[1], a=M[0, 0] * size[0], b=M[0, 1] * size[0],
                   c=M[1, 0] * size[1], d=M[1, 1] * size[1])

    def uv(local):
        dx, dy = local.x - v.ox, local.y - v.oy
        return mi.Point2f(v.a * dx + v.b * dy, v.c * dx + v.d * dy)
    return uv
