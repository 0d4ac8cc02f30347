"""Dr.Jit hygiene: values that enter kernels as inputs, counters summed on
the device, and the kernel log behind ``stats['jit']``.

A Python ``int`` or ``float`` in Dr.Jit arithmetic becomes a literal in the
kernel's source, so a new film size, spp, seed, accuracy or pass index would
compile new kernels.  :func:`values` makes a render's scalars width-1
arrays of host memory (no kernel launch), which kernels read as inputs, so the kernels stay the same whatever the values.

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

_READS = [0]        # host reads so far (read, compress)
_FRAMES = []        # per open Frame: the arrays of values(), frame_cache()


def host(kind, a) -> object:
    """A flat Dr.Jit array of type ``kind`` holding NumPy array ``a``, whose
    memory it maps (no copy, no launch) from a 64-byte aligned copy.  The
    LLVM backend reads mapped memory with the alignment of its address,
    which NumPy leaves to chance: an array of another alignment would make
    another kernel (measured: one kernel compiled anew in a warm render in
    every few)."""
    a = np.asarray(a)
    buf = np.empty(a.size * a.itemsize + 64, np.uint8)
    off = -buf.ctypes.data % 64
    out = buf[off:off + a.size * a.itemsize].view(a.dtype)
    out[...] = a.ravel()
    return kind(out)


_SLOTS = [None, 0]      # values' memory: a 64-byte aligned buffer and its next free slot
SLOT = 16               # 32-bit words per slot: 64 bytes (the LLVM backend reads an
                        # address aligned to less as unaligned: another kernel)
POOL_SLOTS = 2048       # slots per buffer (a new buffer when one is used up)


def _slot(dtype) -> np.ndarray:
    """A fresh one-element array in 64-byte aligned host memory that no
    other value has used (a buffer's slots are never reused: an array
    mapped from it lives on in the kernels that read it)."""
    buf, i = _SLOTS
    if buf is None or i == POOL_SLOTS:
        raw = np.empty(POOL_SLOTS * SLOT + 16, np.uint32)
        off = (-raw.ctypes.data % 64) // 4
        buf, i = raw[off:off + POOL_SLOTS * SLOT], 0
    _SLOTS[0], _SLOTS[1] = buf, i + 1
    return buf[i * SLOT:i * SLOT + 1].view(dtype)


def values(kind, **named) -> SimpleNamespace:
    """``named`` scalars of type ``kind`` (``mi.UInt32``, ``mi.Float``,
    ``mi.Int32``) as kernel inputs: each a width-1 array of 64-byte aligned
    host memory (as :func:`host`; no launch, about a microsecond), which a kernel
    loads once per SIMD packet and broadcasts, whatever its value.  (A
    gather from one array of them at an opaque index would cost a vector
    gather per value per packet; ``dr.opaque`` a launch per value.)

    Made at each call, so that a kernel's inputs are the same whatever the
    values (two equal values are still two inputs).  During a render
    (:class:`Frame`) they are kept until it ends, when no kernel can still
    read them: the LLVM backend queues the free of an array that a running
    kernel may read as a task of its own."""
    dtype = {mi.UInt32: np.uint32, mi.Float: np.float32, mi.Int32: np.int32}[kind]
    keep = _FRAMES[-1][0] if _FRAMES else None
    out = {}
    for name, v in named.items():
        at = _slot(dtype)
        at[0] = v
        out[name] = kind(at)
        if keep is not None:
            keep.append(out[name])
    return SimpleNamespace(**out)


def frame_cache():
    """A dict that lives as long as the current render (None outside one)."""
    return _FRAMES[-1][1] if _FRAMES else None


class Frame:
    """The scope of one render: the arrays of :func:`values` made during
    it live until it ends (after the device is synchronised)."""

    def __enter__(self):
        _FRAMES.append(([], {}))    # (values' arrays, frame_cache())
        return self

    def __exit__(self, *exc):
        dr.sync_thread()
        _FRAMES.pop()
        return False


def one(kind, value):
    """A single value as a kernel input (see :func:`values`)."""
    return values(kind, v=value).v


class Divisor:
    """Integer division by a positive number known on the host, as kernel
    inputs.  A vector integer division by a kernel input is scalarised on
    x86 (sixteen divisions per SIMD packet: 7x the time of a division by a
    literal, measured); this is a multiply-high, a shift and one
    correction: with s = floor(log2 d) and m = min(floor(2^(32 + s) / d),
    2^32 - 1), floor(n / d) is q = mulhi(n, m) >> s or q + 1, for every
    32-bit n (tests/test_jit.py checks it against NumPy)."""

    def __init__(self, d: int):
        d = int(d)
        if not 1 <= d < 1 << 32:
            raise ValueError(f'jit.Divisor: {d} is not a positive 32-bit number')
        s = d.bit_length() - 1
        self.host = d
        v = values(mi.UInt32, d=d, m=min((1 << (32 + s)) // d, (1 << 32) - 1), s=s)
        self.d, self._m, self._s = v.d, v.m, v.s

    def div(self, n):
        """``n // d``."""
        return self.divmod(n)[0]

    def divmod(self, n):
        """``(n // d, n % d)``."""
        n = mi.UInt32(n)
        q = dr.mul_hi(n, self._m) >> self._s
        r = n - q * self.d
        more = r >= self.d
        return dr.select(more, q + 1, q), dr.select(more, r - self.d, r)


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
        # (a host copy: no launch; it is only scattered into and read)
        self.array = host(mi.UInt64, np.zeros(self.CAPACITY, np.uint64))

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
    at every compile) and ``host_reads``.

    Reading the history empties it.  Where the caller records a history of
    its own (``JitFlag.KernelHistory`` on when the render starts), the log
    leaves it alone, so that the caller finds its kernels and the render's
    there afterwards: the summary then counts host reads only
    (``history`` says ``'caller'``)."""

    KEYS = ('compiled', 'cached', 'disk', 'launches', 'codegen_s', 'backend_s', 'host_reads')

    def __init__(self):
        self.stages = {}
        self._flag = None
        self._reads = 0
        self._own = False       # (whether the history is the log's to read)

    def open(self):
        self._flag = dr.flag(dr.JitFlag.KernelHistory)
        self._own = not self._flag
        if self._own:
            dr.set_flag(dr.JitFlag.KernelHistory, True)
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
        for h in (dr.kernel_history() if self._own else ()):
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
        return {**total, 'history': 'own' if self._own else 'caller',
                'stages': {k: dict(v) for k, v in self.stages.items()}}
