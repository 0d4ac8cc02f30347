"""Scenes named so that they can travel to another process: by a Mitsuba XML
file, or by an importable function ``'package.module:function'`` that
returns the scene dict (or a loaded scene).

A job that runs on cluster workers (:mod:`mi_splat.cluster`) sends the name,
never the scene: a loaded ``mi.Scene`` or a dict of live Mitsuba objects
cannot be pickled, and the worker loads the scene itself (file paths are
resolved there: a shared file system, the usual case on a cluster).  The
name also keys the reference cache (:mod:`mi_splat.reference`).
"""

from __future__ import annotations

import hashlib
import importlib
import inspect
import os
import pathlib
import re

FUNCTION = re.compile(r'^[A-Za-z_][\w.]*:[A-Za-z_]\w*$')

REFUSAL = ("the scene must be named so that it can travel: by its XML file, or by an "
           "importable function 'package.module:function' that returns the scene dict "
           "(a loaded scene or a dict of Mitsuba objects cannot be sent to another process)")


def is_function(name) -> bool:
    return isinstance(name, str) and bool(FUNCTION.match(name)) and not os.path.exists(name)


def travelling(scene, who: str) -> str:
    """The name of ``scene`` as it travels: a file's absolute path, or the
    function's ``module:function``.  Anything else is a ``TypeError``."""
    if not isinstance(scene, (str, os.PathLike)):
        raise TypeError(f'{who}: {REFUSAL}; got a {type(scene).__name__}')
    if is_function(scene):
        _function(scene)            # (importable here: a typo fails before any work)
        return scene
    return str(pathlib.Path(scene).resolve())


def _function(name: str):
    module, _, attr = name.partition(':')
    try:
        fn = getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError) as e:
        raise ValueError(f'scene {name!r}: cannot import it ({e})') from None
    if not callable(fn):
        raise ValueError(f'scene {name!r}: {attr} is not a function')
    return fn


def _set_resolution(d: dict, res: int):
    """Every film of the dict ``d`` at ``res`` pixels on its longer side,
    keeping its aspect."""
    for v in d.values():
        if isinstance(v, dict) and isinstance(v.get('film'), dict):
            film = v['film']
            w, h = int(film.get('width', 768)), int(film.get('height', 576))
            s = res / max(w, h)
            film['width'], film['height'] = max(1, round(w * s)), max(1, round(h * s))


def load(name, res: int | None = None, **params):
    """Load the scene ``name``: an XML file (``res`` and ``params`` as its
    ``<default>`` parameters), or a function called with ``res`` and
    ``params`` where its signature takes them (a ``res`` it does not take
    sets the films of the dict it returns)."""
    import mitsuba as mi
    args = {k: v for k, v in params.items() if v is not None}
    if res is not None:
        args['res'] = res
    if not is_function(name):
        return mi.load_file(str(name), **args)
    fn = _function(name)
    accepted = inspect.signature(fn).parameters
    takes_all = any(p.kind == p.VAR_KEYWORD for p in accepted.values())
    late_res = res is not None and 'res' not in accepted and not takes_all
    scene = fn(**{k: v for k, v in args.items() if takes_all or k in accepted})
    if isinstance(scene, dict):
        if late_res:
            _set_resolution(scene, res)
        return mi.load_dict(scene)
    if isinstance(scene, mi.Scene):
        if late_res:
            raise ValueError(f"scene {name!r}: the function takes no 'res' and returns a "
                             'loaded scene, whose resolution cannot be set')
        return scene
    raise TypeError(f'scene {name!r}: the function returned a {type(scene).__name__}, '
                    'not a scene dict')


def stem(name) -> str:
    """A short name for files: the file's stem, or the function's name."""
    return name.rpartition(':')[2] if is_function(name) else pathlib.Path(name).stem


def function_key(name: str) -> bytes:
    """What a scene made by a function depends on, as far as the cache can
    tell: its name and the text of its module (not of what that imports)."""
    module = importlib.import_module(name.partition(':')[0])
    try:
        text = pathlib.Path(inspect.getsourcefile(module)).read_bytes()
    except (TypeError, OSError):
        text = getattr(module, '__version__', '').encode()
    return name.encode() + b'\0' + hashlib.sha1(text).digest()
