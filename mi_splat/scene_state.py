"""What a scene's records depend on, and whether it changed since they were made.

Records hold light that depends on everything in a scene but its sensor:
its emitters, BSDFs and textures, its geometry.  Mitsuba does not tell an
integrator of an edit: ``params.update()`` notifies the edited objects and
their parents (``parameters_changed``), never the integrator
(``mitsuba/python/util.py``).  So each render compares the scene's
parameters with those of the render before, the way ``update()`` itself
finds edits: by the Dr.Jit variables that hold each value
(``dr.detail.collect_indices``), and by value for plain Python and scalar
values (``sensor.film.size``, ``near_clip``).

A parameter's *role* is that of the nearest object above it that is a
sensor, an emitter, a BSDF, a medium or a shape (a texture takes the role
of what it is in: an area light's radiance is ``emitter``, a wall's albedo
``bsdf``).  An edit of the ``sensor`` alone keeps the records (they are in
world space, as a walkthrough reuses them); any other edit makes them anew.

The objects that own the parameters are held (not the scene: it owns its
integrator), and so are the values' variables (a reference to each,
detached, at no copy) until the next comparison, so that Dr.Jit cannot give
a freed variable's index to a new value of the same parameter, and an
in-place write into a held array (``dr.scatter``) makes a new variable instead
of writing over the held one: both would hide an edit. The traversal is made
once per scene; reading the identities costs about 4 us a parameter (23 ms
for a scene of 3,000 shapes and 1,000 materials, 6,000 parameters;
``benchmarks/scene_edits.py``, ``docs/decisions/scene-edits.md``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import drjit as dr
import mitsuba as mi
import numpy as np

# (a role per kind of object: the first that an object above a parameter is)
ROLES = (('sensor', mi.Sensor), ('emitter', mi.Emitter), ('bsdf', mi.BSDF),
         ('medium', mi.Medium), ('shape', mi.Shape))
KEEPS_RECORDS = ('sensor',)       # roles whose edits leave the records right
_JIT_INDEX = 0xFFFFFFFF           # (an index's low half; the high half is AD's)


def _role(node, hierarchy: dict) -> str:
    while node is not None:
        for role, kind in ROLES:
            if isinstance(node, kind):
                return role
        node = hierarchy.get(node, (None, 0))[0]
    return 'scene'


def parameter_value(ptr, cpptype, node):
    """The value of one entry of ``mi.SceneParameters.properties`` (read
    without marking it as read, which ``params[key]`` does)."""
    return ptr if cpptype is None else mi.get_property(ptr, cpptype, node)


def _identity(value):
    """What tells one value of a parameter from another: its Dr.Jit
    variables (without their AD part: enabling gradients is no edit), or,
    for a plain value, the value."""
    ids = dr.detail.collect_indices(value)
    if ids:
        return tuple(int(i) & _JIT_INDEX for i in ids)
    try:
        return ('value', np.asarray(value).tobytes())
    except (TypeError, ValueError):
        return ('value', repr(value))


def _hold(value):
    """A reference to the variables of ``value`` that no write to the
    parameter changes (a new array object, detached; no copy)."""
    return type(value)(dr.detach(value)) if dr.is_array_v(value) else None


@dataclass
class Edits:
    """The parameters a render found changed since the render before."""
    keys: list = field(default_factory=list)     # (key, role) of each changed parameter

    @property
    def keep_records(self) -> bool:
        return all(role in KEEPS_RECORDS for _, role in self.keys)

    def describe(self, most: int = 4) -> str:
        names = ', '.join(f'{k} ({role})' for k, role in self.keys[:most])
        more = f' and {len(self.keys) - most} more' if len(self.keys) > most else ''
        return f'{names}{more}'


class SceneState:
    """The parameters of one scene (traversed once) and their identities at
    the last :meth:`edits`."""

    def __init__(self, scene: mi.Scene):
        params = mi.traverse(scene)
        # (the scene's own flags, allow_thread_reordering, are not followed:
        # they change no light, and holding the scene itself would make a
        # reference cycle through C++, the scene owning its integrator)
        self._entries = [(key, ptr, cpptype, node, _role(node, params.hierarchy))
                         for key, (ptr, cpptype, node, _) in params.properties.items()
                         if params.hierarchy[node][0] is not None]
        self._tokens, self._held = {}, {}
        self.edits()

    def edits(self) -> Edits:
        """The parameters changed since the last call (or since the state
        was made), each with its role; the changed ones' variables held
        anew."""
        changed = []
        for key, ptr, cpptype, node, role in self._entries:
            value = parameter_value(ptr, cpptype, node)
            token = _identity(value)
            if token != self._tokens.get(key):
                if key in self._tokens:
                    changed.append((key, role))
                self._tokens[key], self._held[key] = token, _hold(value)
        return Edits(changed)
