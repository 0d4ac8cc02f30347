"""Hemispherical harmonics (HSH; Gautron, Krivanek, Pattanaik, Bouatouch 2004).

The HSH basis is the spherical harmonics basis with its polar angle remapped
onto the hemisphere (``x = 2 cos(theta) - 1``) and renormalised, so that the
n^2 functions of order n (bands l = 0 .. n-1) are orthonormal over the upper
hemisphere::

    H_l^m  = sqrt(2) K_l^m cos(m phi) P_l^m(2 cos(theta) - 1)       m > 0
    H_l^0  =         K_l^0            P_l^0(2 cos(theta) - 1)
    H_l^-m = sqrt(2) K_l^m sin(m phi) P_l^m(2 cos(theta) - 1)       m > 0
    K_l^m  = sqrt((2 l + 1) (l - m)! / (2 pi (l + m)!))

Coefficient ``(l, m)`` is stored at index ``l^2 + l + m``.  Everything here
works on NumPy arrays (float64, for tables and tests) and, through the same
code, on Dr.Jit arrays (for kernels): the recurrences use only arithmetic.

Rotation between local frames.  HSH are closed under rotations about the
normal (z), which mix the pair (m, -m) by the angle ``m alpha``
(:func:`rotate_z`, exact).  A tilt of the normal is not closed: the rotated
function leaves the hemisphere on one side and is undefined on the other.
:func:`tilt_matrix` is its exact Galerkin form, the HSH projection of the
tilted function (zero where it has no data), computed by quadrature over the
part of the new hemisphere that the old one covers; :func:`rotate` composes
z-rotation, tilt and z-rotation (ZYZ Euler angles), and
:func:`rotate_reference` projects the rotated function by brute force (for
tests).  A tilt about y maps cosine-type coefficients (m >= 0) only to
cosine-type ones, and sine-type to sine-type, so the tilt matrix is block
diagonal with two blocks.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

MAX_ORDER = 20


def count(order: int) -> int:
    """Number of coefficients of an order-``order`` expansion."""
    return order * order


def index(l: int, m: int) -> int:
    return l * l + l + m


def lm(order: int):
    """Arrays (l, m) of every coefficient index below ``order^2``."""
    ls = np.concatenate([np.full(2 * l + 1, l) for l in range(order)]).astype(np.int64)
    ms = np.concatenate([np.arange(-l, l + 1) for l in range(order)]).astype(np.int64)
    return ls, ms


@lru_cache(maxsize=None)
def _k(l: int, m: int) -> float:
    return math.sqrt((2 * l + 1) * math.factorial(l - m) / (2 * math.pi * math.factorial(l + m)))


def basis(order: int, cos_theta, cos_phi, sin_phi, sqrt=np.sqrt):
    """The ``order^2`` basis functions at the given directions, as a list in
    index order.  Works on NumPy arrays and on Dr.Jit arrays (pass
    ``sqrt=dr.sqrt``); ``cos_phi``, ``sin_phi`` of the azimuth."""
    if not 1 <= order <= MAX_ORDER:
        raise ValueError(f'hsh: order must be in [1, {MAX_ORDER}], got {order}')
    x = 2.0 * cos_theta - 1.0
    # sqrt(1 - x^2) = 2 sqrt(cos (1 - cos)), kept non-negative
    s = 2.0 * sqrt(cos_theta * (1.0 - cos_theta) + 0.0 * cos_theta)
    # cos(m phi), sin(m phi) by the Chebyshev recurrence
    cm, sm = [1.0 + 0.0 * cos_phi], [0.0 * cos_phi]
    for m in range(1, order):
        cm.append(cm[-1] * cos_phi - sm[-1] * sin_phi)
        sm.append(sm[-1] * cos_phi + cm[-2] * sin_phi)
    out = [None] * count(order)
    pmm = 1.0 + 0.0 * x
    for m in range(order):
        if m > 0:
            pmm = pmm * (-(2 * m - 1)) * s            # P_m^m
        p_prev, p = None, pmm
        for l in range(m, order):
            if l == m + 1:
                p_prev, p = p, x * (2 * m + 1) * pmm
            elif l > m + 1:
                p_prev, p = p, ((2 * l - 1) * x * p - (l + m - 1) * p_prev) / (l - m)
            if m == 0:
                out[index(l, 0)] = _k(l, 0) * p
            else:
                kp = math.sqrt(2.0) * _k(l, m) * p
                out[index(l, m)] = kp * cm[m]
                out[index(l, -m)] = kp * sm[m]
    return out


def basis_np(order: int, d) -> np.ndarray:
    """Basis at unit directions ``d`` (..., 3) in the local frame: (..., order^2)."""
    d = np.asarray(d, np.float64)
    rxy = np.hypot(d[..., 0], d[..., 1])
    safe = np.where(rxy > 0, rxy, 1.0)
    cp = np.where(rxy > 0, d[..., 0] / safe, 1.0)
    sp = np.where(rxy > 0, d[..., 1] / safe, 0.0)
    return np.stack(basis(order, np.clip(d[..., 2], 0.0, 1.0), cp, sp), axis=-1)


# ----------------------------------------------------------------------------
#                               Quadrature
# ----------------------------------------------------------------------------

def quadrature(n_theta: int, n_phi: int, theta_max=None):
    """Directions (N, 3) and weights (N,) integrating over the hemisphere
    (Gauss-Legendre in theta, midpoint in phi).  ``theta_max(phi)`` limits
    each azimuth's polar range (default pi/2)."""
    g, gw = np.polynomial.legendre.leggauss(n_theta)
    phi = (np.arange(n_phi) + 0.5) * (2 * np.pi / n_phi)
    tmax = np.full(n_phi, np.pi / 2) if theta_max is None else theta_max(phi)
    theta = 0.5 * (g[None, :] + 1.0) * tmax[:, None]              # (n_phi, n_theta)
    w = 0.5 * gw[None, :] * tmax[:, None] * np.sin(theta) * (2 * np.pi / n_phi)
    st = np.sin(theta)
    d = np.stack([st * np.cos(phi)[:, None], st * np.sin(phi)[:, None], np.cos(theta)], -1)
    return d.reshape(-1, 3), w.reshape(-1)


def project(f, order: int, n_theta: int = 64, n_phi: int = 128) -> np.ndarray:
    """HSH coefficients (order^2, ...) of ``f(d)`` over the hemisphere, with
    ``d`` (N, 3) local directions and ``f`` returning (N, ...)."""
    d, w = quadrature(n_theta, n_phi)
    values = np.asarray(f(d), np.float64)
    return np.einsum('ni,n...->i...', basis_np(order, d), w.reshape((-1,) + (1,) * (values.ndim - 1)) * values)


def evaluate(coeffs, d) -> np.ndarray:
    """The function with coefficients ``coeffs`` (order^2, ...) at directions ``d``."""
    coeffs = np.asarray(coeffs, np.float64)
    order = int(round(math.sqrt(coeffs.shape[0])))
    return np.einsum('ni,i...->n...', basis_np(order, d), coeffs)


# ----------------------------------------------------------------------------
#                                Rotation
# ----------------------------------------------------------------------------

def rotate_z(coeffs, alpha):
    """Coefficients of ``f'(theta, phi) = f(theta, phi + alpha)``: the function
    seen from a frame rotated by ``alpha`` about the normal (exact)."""
    c = np.array(coeffs, np.float64, copy=True)
    order = int(round(math.sqrt(c.shape[0])))
    alpha = np.asarray(alpha, np.float64)
    for l in range(order):
        for m in range(1, l + 1):
            a, b = c[index(l, m)].copy(), c[index(l, -m)].copy()
            cs, sn = np.cos(m * alpha), np.sin(m * alpha)
            c[index(l, m)] = a * cs + b * sn
            c[index(l, -m)] = -a * sn + b * cs
    return c


def ry(beta) -> np.ndarray:
    """Rotation matrix about y by ``beta`` (takes z towards +x)."""
    c, s = math.cos(beta), math.sin(beta)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def tilt_matrix(order: int, beta: float, n_theta: int | None = None, n_phi: int = 512) -> np.ndarray:
    """Galerkin matrix T (order^2 x order^2) of a tilt by ``beta`` about y.

    If a function has coefficients ``c`` in frame F, its projection onto the
    HSH of the frame F'' whose normal is ``Ry(beta) z`` is ``T @ c``:
    ``T_ij = int_{H''} H_i(w) H_j(Ry(beta) w) [Ry(beta) w in H] dw``.
    The integral runs over the part of H'' inside H, where the integrand is
    smooth (Gauss-Legendre in theta up to the boundary, per azimuth)."""
    n_theta = n_theta or 2 * order + 8
    sb, cb = math.sin(beta), math.cos(beta)
    d, w = quadrature(n_theta, n_phi,
                      lambda phi: np.minimum(np.pi / 2,
                                             np.arctan2(cb, np.maximum(np.cos(phi), 0.0) * sb)))
    d_old = d @ ry(beta).T
    return (basis_np(order, d) * w[:, None]).T @ basis_np(order, d_old)


def euler_zyz(frame_from: np.ndarray, frame_to: np.ndarray):
    """Angles (alpha, beta, gamma) relating two local frames (rows s, t, n in
    world coordinates): ``frame_to`` is ``frame_from`` turned about its
    normal by alpha, tilted about the new y by beta, turned about the tilted
    normal by gamma."""
    n_to = frame_from @ frame_to[2]          # new normal in old coordinates
    beta = math.acos(max(-1.0, min(1.0, n_to[2])))
    alpha = math.atan2(n_to[1], n_to[0]) if beta > 1e-12 else 0.0
    ca, sa = math.cos(alpha), math.sin(alpha)
    rz = np.array([[ca, -sa, 0.0], [sa, ca, 0.0], [0.0, 0.0, 1.0]])
    tilted = (rz @ ry(beta)).T @ frame_from  # rows: axes of the tilted frame (world)
    s_to = tilted @ frame_to[0]
    gamma = math.atan2(s_to[1], s_to[0])
    return alpha, beta, gamma


def rotate(coeffs, frame_from, frame_to, tilt=None):
    """Coefficients in ``frame_to`` of the function with ``coeffs`` in
    ``frame_from`` (frames as 3x3 arrays of rows s, t, n): z-rotation, the
    Galerkin tilt, z-rotation.  ``tilt(beta)`` may supply a tabulated tilt
    matrix; by default it is computed."""
    coeffs = np.asarray(coeffs, np.float64)
    order = int(round(math.sqrt(coeffs.shape[0])))
    alpha, beta, gamma = euler_zyz(np.asarray(frame_from, np.float64),
                                   np.asarray(frame_to, np.float64))
    c = rotate_z(coeffs, alpha)
    if beta > 1e-12:
        T = tilt(beta) if tilt is not None else tilt_matrix(order, beta)
        c = np.einsum('ij,j...->i...', T, c)
    return rotate_z(c, gamma)


def rotate_reference(coeffs, frame_from, frame_to, n_theta: int = 256, n_phi: int = 512):
    """Brute-force rotation for tests: project ``f`` (given in ``frame_from``)
    onto the HSH of ``frame_to`` on a fine grid (zero outside its hemisphere)."""
    coeffs = np.asarray(coeffs, np.float64)
    order = int(round(math.sqrt(coeffs.shape[0])))
    frame_from, frame_to = np.asarray(frame_from, np.float64), np.asarray(frame_to, np.float64)

    def f(d_to):
        world = d_to @ frame_to
        d_from = world @ frame_from.T
        v = evaluate(coeffs, d_from)
        return np.where((d_from[:, 2] > 0).reshape((-1,) + (1,) * (v.ndim - 1)), v, 0.0)
    return project(f, order, n_theta, n_phi)


class TiltTable:
    """Tilt matrices tabulated over beta in [0, beta_max] (linear
    interpolation), in block order: cosine-type coefficients (m >= 0) first,
    then sine-type, each block dense, the rest zero and not stored."""

    def __init__(self, order: int, beta_max: float = math.pi / 2, steps: int = 91):
        self.order, self.beta_max, self.steps = order, beta_max, steps
        ls, ms = lm(order)
        self.perm = np.concatenate([np.flatnonzero(ms >= 0), np.flatnonzero(ms < 0)])
        self.n_cos = int(np.count_nonzero(ms >= 0))
        betas = np.linspace(0.0, beta_max, steps)
        T = np.stack([tilt_matrix(order, b) for b in betas])[:, self.perm][:, :, self.perm]
        self.table = T   # (steps, n, n) in block order

    def __call__(self, beta: float) -> np.ndarray:
        """Interpolated tilt matrix in standard index order (for NumPy use)."""
        t = min(max(beta / self.beta_max, 0.0), 1.0) * (self.steps - 1)
        i = min(int(t), self.steps - 2)
        f = t - i
        Tb = (1 - f) * self.table[i] + f * self.table[i + 1]
        inv = np.argsort(self.perm)
        return Tb[inv][:, inv]


@lru_cache(maxsize=None)
def tilt_table(order: int) -> TiltTable:
    """The :class:`TiltTable` of ``order``, built once per process (host data:
    3.6 s at order 10)."""
    return TiltTable(order)
