"""Error metrics and the equal-error comparison of two methods."""

from __future__ import annotations

import numpy as np


def relmse(img, ref, eps: float = 1e-2) -> float:
    """Relative mean squared error ``mean((img - ref)^2 / (ref^2 + eps))`` over
    pixels and channels."""
    img, ref = np.asarray(img, np.float64), np.asarray(ref, np.float64)
    return float(np.mean((img - ref) ** 2 / (ref ** 2 + eps)))


def relmse_map(img, ref, eps: float = 1e-2) -> np.ndarray:
    """Per-pixel relative squared error (mean over channels)."""
    img, ref = np.asarray(img, np.float64), np.asarray(ref, np.float64)
    return np.mean((img - ref) ** 2 / (ref ** 2 + eps), axis=-1)


def flip(img, ref) -> float:
    """Mean HDR-FLIP error (NVIDIA's perceptual metric, flip-evaluator)."""
    import flip_evaluator

    _, mean, _ = flip_evaluator.evaluate(np.ascontiguousarray(ref, np.float32),
                                         np.ascontiguousarray(img, np.float32), 'HDR',
                                         applyMagma=False)
    return float(mean)


def equal_error_time(curve, target: float) -> float:
    """Seconds a method needs to reach error ``target``, from its measured
    ``curve`` of (seconds, error) points: linear interpolation in log-log space,
    extrapolated beyond the measured range with the Monte Carlo slope
    (error ~ 1 / time)."""
    curve = sorted(curve)
    t = np.log([c[0] for c in curve])
    e = np.log([c[1] for c in curve])
    lt = np.log(target)
    for i in range(len(curve) - 1):
        lo, hi = sorted((e[i], e[i + 1]))
        if lo <= lt <= hi and e[i] != e[i + 1]:
            f = (lt - e[i]) / (e[i + 1] - e[i])
            return float(np.exp(t[i] + f * (t[i + 1] - t[i])))
    i = int(np.argmin(e)) if lt < e.min() else int(np.argmax(e))
    return float(np.exp(t[i] + (e[i] - lt)))
