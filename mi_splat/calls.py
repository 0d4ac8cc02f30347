"""How Mitsuba calls an integrator, and what the splat refuses there.

Mitsuba calls ``render()`` from ``mi.render`` (inside a ``dr.custom``
operation, ``mitsuba/python/util.py``), with a seed that may be a Python
int or a Dr.Jit ``UInt32``; it calls ``render_forward`` and
``render_backward`` when gradients are asked for; and an integrator nested
in ``aov`` or ``moment`` is asked for ``sample()`` once per ray (and, in
``aov``, for ``render()`` too).  This module turns each of these into
something the render can use, or into one line that says what to use
instead, before any work is done (``docs/decisions/workflows.md``).
"""

from __future__ import annotations

import sys
import threading

import drjit as dr
import mitsuba as mi

from . import PLUGIN_NAME as NAME
from .scene_state import parameter_value

NOT_NESTED = (
    f"{NAME} cannot be nested in another integrator ('aov', 'moment'): those ask it for "
    "sample() ray by ray, and the cache splats whole images. For its own layers use its "
    "'aovs' parameter (e.g. 'aovs': 'direct,indirect'); for Mitsuba's AOVs (normals, depth) "
    "render {'type': 'aov', 'aovs': '...'} on its own beside it")

NOT_DIFFERENTIABLE = (
    f"{NAME} is not differentiable (its records are made by a search that has no "
    "derivative): render gradients with Mitsuba's 'prb' integrator (same max_depth)")


def refuse(message: str, kind=NotImplementedError):
    """Raise ``kind(message)``, the message logged first: Mitsuba reports an
    error raised inside a plugin call after its own context and a
    traceback, and the first line a user reads should say what is wrong."""
    mi.Log(mi.LogLevel.Warn, message)
    raise kind(message)


def seed_value(seed) -> int:
    """A render's seed as a Python int in [0, 2^32): a Python or NumPy
    integer, or a one-entry Dr.Jit integer array (``mi.UInt32``, literal or
    opaque; read once here)."""
    if dr.is_array_v(seed):
        if dr.width(seed) != 1 or dr.type_v(seed) not in (dr.VarType.UInt32, dr.VarType.Int32,
                                                          dr.VarType.UInt64, dr.VarType.Int64):
            refuse(f'{NAME}: a seed is one integer, got {type(seed).__name__} of width '
                   f'{dr.width(seed)}', ValueError)
        value = int(seed[0])
    else:
        try:
            value = int(seed)
        except (TypeError, ValueError):
            value = None
        if value is None or value != seed:
            refuse(f'{NAME}: a seed is an integer, got {seed!r}', ValueError)
    if not 0 <= value < 1 << 32:
        refuse(f'{NAME}: a seed is in [0, 2^32 - 1], got {value}', ValueError)
    return value


def _render_op(frame):
    """The locals of ``mi.render``'s custom operation if ``frame`` is its
    ``eval`` (the caller of ``render()`` under ``mi.render``), else None."""
    if frame is None or frame.f_code is not mi.python.util._RenderOp.eval.__code__:
        return None
    return frame.f_locals


def check_call(integrator, frame):
    """Refuse, before any work, a ``render()`` called by ``frame`` that the
    splat cannot serve: one that ``mi.render`` makes with parameters whose
    gradients are enabled (gradients are asked for), and one that another
    integrator makes, which has this one nested (``aov``)."""
    op = _render_op(frame)
    if op is None:
        return
    if op.get('integrator') is not None and op['integrator'] is not integrator:
        refuse(NOT_NESTED)
    params = op.get('params')
    if params is not None:
        with dr.resume_grad():      # (the custom operation's eval suspends gradients)
            asked = any(dr.grad_enabled(parameter_value(ptr, cpptype, node))
                        for ptr, cpptype, node, _ in params.properties.values())
        if asked:
            refuse(NOT_DIFFERENTIABLE)


class LoadSite:
    """Where an integrator was loaded: the Python frame that called the
    loader (``mi.load_dict``, ``mi.load_file``) and its instruction.  Mitsuba
    may make a plugin on a worker thread of its own, which has no Python
    frame: the loading call is then one of the other threads' current
    frames (``sys._current_frames``), each kept.

    Mitsuba's ``aov`` and ``moment`` ask a nested integrator for
    ``aov_names()`` from C++ while they are loaded: within the very loader
    call that made it (the same frame, at the same instruction), or from a
    thread with no Python caller.  A user's own call comes from Python,
    after the loader returned."""

    def __init__(self, frames):
        self._at = {(id(f), f.f_lasti, id(f.f_code)) for f in frames}

    def nesting(self, caller) -> bool:
        """Whether ``caller`` (the frame that called ``aov_names``) means a
        parent integrator is being loaded around this one."""
        return caller is None or (id(caller), caller.f_lasti, id(caller.f_code)) in self._at

    @staticmethod
    def of(frame) -> 'LoadSite':
        """The load site of an integrator whose ``__init__`` was called
        from ``frame``: the frame above the package's plugin factory, where
        the factory made it."""
        while frame is not None and frame.f_globals.get('__name__') == __package__:
            frame = frame.f_back
        if frame is not None:
            return LoadSite([frame])
        me = threading.get_ident()
        return LoadSite([f for t, f in sys._current_frames().items() if t != me])


def caller():
    """The frame that called the function calling this one, or None where
    there is none (a call from C++ on a thread with no Python frames)."""
    try:
        return sys._getframe(2)
    except ValueError:
        return None
