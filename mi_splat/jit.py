"""Dr.Jit hygiene: values that enter kernels as inputs, counters summed on
the device, and the kernel log behind ``stats['jit']``.

A Python ``int`` or ``float`` in Dr.Jit arithmetic becomes a literal in the
kernel's source, so a new film size, spp, seed, accuracy or pass index would
compile new kernels.  :func:`values` puts a render's scalars into one array
(a host copy: no kernel launch) that kernels read through an opaque index,
so the kernels stay the same whatever the values.  (A gather at a literal
index is read on the host and folded into a literal again; ``dr.opaque``
costs a launch per value.)

:class:`Counters` are summed by atomics inside the kernels that produce
them (rays cast, records clamped, invalid samples) and read once, at the
end of a render, instead of a ``dr.count`` (six launches and a host read
each) per quantity.  :func:`read` and :func:`compress` are the only ways
the pipeline reads device values on the host; they count the reads.

:class:`KernelLog` turns Dr.Jit's kernel history into per-stage counts of
kernels compiled, taken from the cache (memory or disk), launched, the
codegen and backend seconds, and the host reads.
"""

from __future__ import annotations

from types import SimpleNamespace

import drjit as dr
import mitsuba as mi
import numpy as np

_ZERO = {}          # variant -> opaque UInt32 zero (one launch per process)
_READS = [0]        # host reads so far (read, compress)
_FRAMES = []        # the arrays of values() made during each open Frame


def zero() -> mi.UInt32:
    """An opaque UInt32 0: the index through which kernels read
    :func:`values` (made once per process and variant)."""
    key = mi.variant()
    z = _ZERO.get(key)
    if z is None:
        z = _ZERO[key] = dr.opaque(mi.UInt32, 0)
    return z


def values(kind, **named) -> SimpleNamespace:
    """``named`` scalars of type ``kind`` (``mi.UInt32``, ``mi.Float``) as
    kernel inputs: one array on the device (copied from the host), each
    value a gather of it at an opaque index.  The result's attributes are
    width-1 Dr.Jit values that broadcast in any kernel.

    During a render (:class:`Frame`) the array is kept until the render
    ends, when no kernel can still read it (the LLVM backend queues the
    free of an array that a running kernel may read as a task of its
    own).  Arrays are not shared between renders: a kernel's inputs are
    ordered by when they were made, so an array kept from an earlier
    render would give the kernels of the next another order, and another
    compilation."""
    dtype = {mi.UInt32: np.uint32, mi.Float: np.float32, mi.Int32: np.int32}[kind]
    vals = [dtype(v).item() for v in named.values()]
    # (at least two entries: a width-1 array would be a literal itself)
    arr = kind(np.array(vals + [0] * max(0, 2 - len(vals)), dtype))
    if _FRAMES:
        _FRAMES[-1][0].append(arr)
    z = zero()
    return SimpleNamespace(**{k: dr.gather(kind, arr, z + i) for i, k in enumerate(named)})


def frame_cache():
    """A dict that lives as long as the current render (None outside one)."""
    return _FRAMES[-1][1] if _FRAMES else None


class Frame:
    """The scope of one render: the arrays of :func:`values` made during
    it live until it ends (after the device is synchronised)."""

    def __enter__(self):
        zero()                      # (before anything else the render makes)
        _FRAMES.append(([], {}))
        return self

    def __exit__(self, *exc):
        dr.sync_thread()
        _FRAMES.pop()
        return False


def one(kind, value):
    """A single value as a kernel input (see :func:`values`)."""
    return values(kind, v=value).v


def divisor(value) -> mi.UInt32:
    """A positive UInt32 kernel input that integer division may use: masked
    and padding lanes read 0 from a gather, and an integer division by 0
    kills the process (SIGFPE), so the value is kept at 1 or more there."""
    return dr.maximum(one(mi.UInt32, value), 1)


HOST_ZEROS = 1 << 20     # arrays up to this size are zeroed on the host (see zeros)


def zeros(kind, size: int):
    """A zero-filled array of ``size`` entries of ``kind`` (a flat type):
    copied from the host up to :data:`HOST_ZEROS` entries (no kernel
    launch), filled on the device above (a memset launch, no host copy)."""
    if size <= HOST_ZEROS:
        dtype = {mi.Float: np.float32, mi.UInt32: np.uint32, mi.UInt64: np.uint64}[kind]
        return kind(np.zeros(size, dtype))
    return dr.zeros(kind, size)


def read(x) -> np.ndarray:
    """A device array on the host (counted as a host read)."""
    _READS[0] += 1
    return np.array(x)


def read_int(x) -> int:
    """The first entry of a device array as a Python int (a host read)."""
    return int(read(x).ravel()[0])


def compress(mask):
    """``dr.compress(mask)``: its size is a host read."""
    _READS[0] += 1
    return dr.compress(mask)


def host_reads() -> int:
    return _READS[0]


class Hidden:
    """A Python object a symbolic loop reads without taking it for loop
    state (Dr.Jit traverses dataclasses it finds in a loop's variables, and
    fails writing back the fields of a frozen one)."""
    __slots__ = ('value',)

    def __init__(self, value):
        self.value = value


class Counters:
    """Named counters summed on the device.  A counter's slot is fixed for
    the process (the first use of a name takes the next slot), so that the
    kernels that add to it are the same in every render."""

    SLOTS: dict = {}
    CAPACITY = 64

    def __init__(self):
        self.array = zeros(mi.UInt64, self.CAPACITY)

    @classmethod
    def slot(cls, name: str) -> int:
        if name not in cls.SLOTS:
            if len(cls.SLOTS) >= cls.CAPACITY:
                raise RuntimeError('mi_splat.jit.Counters: too many counters')
            cls.SLOTS[name] = len(cls.SLOTS)
        return cls.SLOTS[name]

    def add(self, name: str, value=1, active=True):
        """Add ``value`` (per lane, where ``active``) to counter ``name``;
        it runs in the kernel that evaluates ``value``."""
        dr.scatter_reduce(dr.ReduceOp.Add, self.array, mi.UInt64(value),
                          mi.UInt32(self.slot(name)), active, mode=dr.ReduceMode.Local)

    def read(self) -> dict:
        """Every counter (one host read)."""
        a = read(self.array)
        return {name: int(a[i]) for name, i in self.SLOTS.items()}


# =============================================================================
#                               The kernel log
# =============================================================================

class KernelLog:
    """Per-stage kernel statistics of one render from Dr.Jit's kernel
    history (on while the log is open; the entries it reads are consumed).

    For each stage: ``compiled`` (kernels not in Dr.Jit's cache), ``cached``
    (taken from the in-memory cache), ``disk`` (loaded from the on-disk
    cache), ``launches`` (every operation the history records: kernels,
    reductions, copies, fills), ``codegen_s`` and ``backend_s`` (seconds of
    IR generation, paid at every launch, and of LLVM/PTX compilation, paid
    at every compile) and ``host_reads``."""

    KEYS = ('compiled', 'cached', 'disk', 'launches', 'codegen_s', 'backend_s', 'host_reads')

    def __init__(self):
        self.stages = {}
        self._flag = None
        self._reads = 0

    def open(self):
        self._flag = dr.flag(dr.JitFlag.KernelHistory)
        dr.set_flag(dr.JitFlag.KernelHistory, True)
        dr.kernel_history_clear()
        self._reads = host_reads()
        return self

    def close(self):
        if self._flag is not None:
            dr.set_flag(dr.JitFlag.KernelHistory, self._flag)
            self._flag = None

    def harvest(self, stage: str):
        """Attribute the launches since the last harvest to ``stage``."""
        if self._flag is None:
            return
        st = self.stages.setdefault(stage, dict.fromkeys(self.KEYS, 0))
        for h in dr.kernel_history():
            st['launches'] += 1
            if h['type'] != dr.KernelType.JIT:
                continue
            if not h.get('cache_hit'):
                st['compiled'] += 1
            elif h.get('cache_disk'):
                st['disk'] += 1
            else:
                st['cached'] += 1
            st['codegen_s'] += h.get('codegen_time', 0.0) / 1e3
            st['backend_s'] += h.get('backend_time', 0.0) / 1e3
        reads = host_reads()
        st['host_reads'] += reads - self._reads
        self._reads = reads

    def summary(self) -> dict:
        """Totals over the stages, and ``stages`` with each stage's own."""
        total = dict.fromkeys(self.KEYS, 0)
        for st in self.stages.values():
            for k in self.KEYS:
                total[k] += st[k]
        return {**total, 'stages': {k: dict(v) for k, v in self.stages.items()}}


def join(parts: list) -> dict:
    """The sum of several :meth:`KernelLog.summary` results (bands, views)."""
    out = dict.fromkeys(KernelLog.KEYS, 0)
    out['stages'] = {}
    for p in parts:
        for k in KernelLog.KEYS:
            out[k] += p[k]
        for name, st in p['stages'].items():
            acc = out['stages'].setdefault(name, dict.fromkeys(KernelLog.KEYS, 0))
            for k in KernelLog.KEYS:
                acc[k] += st[k]
    return out
