"""Progress bars (tqdm) for the long parts: references, sweeps, benchmarks."""

from __future__ import annotations


def progress(iterable, desc: str = '', enabled: bool = True, total: int | None = None):
    """Wrap ``iterable`` in a tqdm bar when ``enabled`` (and tqdm is present)."""
    if not enabled:
        return iterable
    try:
        from tqdm.auto import tqdm
    except ImportError:  # pragma: no cover - tqdm is a dependency
        return iterable
    return tqdm(iterable, desc=desc, total=total, leave=False)
