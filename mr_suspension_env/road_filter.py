"""ISO 8608 roads as the output of a second-order shaping filter, generated sample by sample.

The road height z(t) [m] and its velocity v = z' [m/s] form the 2-state linear SDE

    z'' = -(a + c) z' - a c z + b w(t),
    a = 2 pi n_min V,   c = 2 pi n_max V,   b = 2 pi n0 c sqrt(Gd(n0) V),

driven by white noise w of one-sided PSD 1 (E[w(t) w(s)] = delta(t - s) / 2), with V the speed
[m/s], n0 = 0.1 cycles/m and Gd(n0) [m^3], n_min, n_max [cycles/m] as in ISO 8608 ("Mechanical
vibration - Road surface profiles - Reporting of measured data"). The one-sided height PSD is

    G(f) = b^2 / ((w^2 + a^2) (w^2 + c^2)),   w = 2 pi f,

which for a << w << c is ISO's Gd(n0) n0^2 V / f^2 (waviness 2) and rolls off smoothly below
n_min V and above n_max V: the filtered-white-noise road model of the vehicle-dynamics
literature (e.g. J. Y. Wong, "Theory of Ground Vehicles", on road roughness as a random process;
shaping filters for road inputs in the semi-active suspension literature).

In state-space form x = [z, v], x' = A x + B w with A = [[0, 1], [-a c, -(a + c)]], B = [0, b].
Sampled at step h [s] the SDE is discretised exactly (no approximation in h):

    x_{j+1} = Phi x_j + L xi_j,   Phi = expm(A h),   L = chol(Q),
    Q = integral_0^h e^{A s} B B^T e^{A^T s} ds / 2   (Van Loan's block exponential),

xi_j two independent unit-variance deviates from :func:`road_noise`. A stream started from
x_0 ~ N(0, P_inf), P_inf the stationary covariance, is stationary from its first sample.

The deviates are counter-based (a hash of a 64-bit key and the sample index), so that a
compiled kernel can generate each car's road on the fly with two numbers of per-car state
(key and index) besides x: a reset costs O(1) per car.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg
from numba import njit
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "N_FILTER_COEFFS", "PHI00", "PHI01", "PHI10", "PHI11", "L00", "L10", "L11",
    "shaping_filter", "drift_matrix", "stationary_covariance", "filter_psd", "discretise",
    "road_noise", "road_filter_step", "generate_filtered",
]

#: Length of the packed coefficient vector [PHI00, PHI01, PHI10, PHI11, L00, L10, L11] of one
#: road; a batch of roads is a (N_FILTER_COEFFS, n) array, one road per column.
N_FILTER_COEFFS = 7
# indices into the packed coefficients: Phi row-major, then the lower Cholesky factor L of Q
PHI00, PHI01, PHI10, PHI11, L00, L10, L11 = range(N_FILTER_COEFFS)

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)  # splitmix64's Weyl increment
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_SHIFT16, _SHIFT27, _SHIFT30, _SHIFT31 = (np.uint64(s) for s in (16, 27, 30, 31))
_SHIFT32 = np.uint64(32)
_LOW16_PAIRS = np.uint64(0x0000FFFF0000FFFF)  # fields 0 and 2 of a word
_LOW32 = np.uint64(0xFFFFFFFF)
_TWO = np.uint64(2)
# sum of four (u + 0.5) / 65536 is (s + 2) / 65536, s the sum of the four 16-bit fields u
_FIELD_SCALE = math.sqrt(3.0) / 65536.0
_FIELD_OFFSET = math.sqrt(3.0) * (2.0 / 65536.0 - 2.0)


# ----------------------------------------------------------------------------- continuous model

def shaping_filter(speed: float, gd_n0: float, n_min: float, n_max: float,
                   n0: float = 0.1) -> tuple[float, float, float]:
    """Filter constants (a [1/s], b [m/s^1.5], c [1/s]) for speed [m/s], Gd(n0) [m^3] and the
    band n_min, n_max [cycles/m] (n0 [cycles/m] the ISO 8608 reference frequency)."""
    a = 2.0 * math.pi * n_min * speed
    c = 2.0 * math.pi * n_max * speed
    b = 2.0 * math.pi * n0 * c * math.sqrt(gd_n0 * speed)
    return a, b, c


def drift_matrix(a: float, c: float) -> NDArray[np.float64]:
    """A = [[0, 1], [-a c, -(a + c)]] [1/s, 1/s^2] of x = [z, v]."""
    return np.array([[0.0, 1.0], [-a * c, -(a + c)]])


def stationary_covariance(a: float, b: float, c: float) -> NDArray[np.float64]:
    """P_inf, the solution of A P + P A^T + B B^T / 2 = 0 (closed form, diagonal) [m^2, m^2/s^2].

    var z = b^2 / (4 a c (a + c)), var v = b^2 / (4 (a + c)); z and v are uncorrelated.
    """
    return np.diag([b * b / (4.0 * a * c * (a + c)), b * b / (4.0 * (a + c))])


def filter_psd(f: ArrayLike, a: float, b: float, c: float) -> NDArray[np.float64]:
    """One-sided height PSD b^2 / ((w^2 + a^2)(w^2 + c^2)) [m^2/Hz], w = 2 pi f, f [Hz]."""
    w2 = (2.0 * math.pi * np.asarray(f, dtype=np.float64)) ** 2
    return b * b / ((w2 + a * a) * (w2 + c * c))


def discretise(a: float, b: float, c: float, h: float) -> NDArray[np.float64]:
    """Packed coefficients [PHI00, PHI01, PHI10, PHI11, L00, L10, L11] of the exact step h [s].

    Phi = expm(A h) and Q come from Van Loan's block exponential on a step h0 = h / 2^k short
    enough that (a + c) h0 <= 0.5, followed by k doublings Q <- Phi Q Phi^T + Q, Phi <- Phi^2
    (sums of positive semi-definite terms: no cancellation). A single block exponential over a
    long step loses accuracy as e^{2 (a + c) h} (the block holds e^{+A h} and e^{-A h}).
    """
    doublings = max(0, math.ceil(math.log2((a + c) * h / _MAX_VAN_LOAN_STEP)))
    phi, q = _van_loan(a, b, c, h / 2**doublings)
    for _ in range(doublings):
        q = phi @ q @ phi.T + q
        phi = phi @ phi
    chol = np.linalg.cholesky(0.5 * (q + q.T))
    return np.array([phi[0, 0], phi[0, 1], phi[1, 0], phi[1, 1],
                     chol[0, 0], chol[1, 0], chol[1, 1]])


_MAX_VAN_LOAN_STEP = 0.5  # largest (a + c) h0 of one block exponential


def _van_loan(a: float, b: float, c: float, h: float) -> tuple[NDArray[np.float64],
                                                                NDArray[np.float64]]:
    """Phi [-, s, 1/s, -] and Q [m^2, m^2/s, m^2/s^2] of one short step h [s].

    The block exponential is taken in the dimensionless coordinates tau = t / h,
    y = [z, h v] / (b h^1.5), where every entry is of order one, so that each entry of Phi and
    Q comes out accurate to rounding (in [z, v] the entries of Q span many orders of magnitude).
    """
    a_tilde = np.array([[0.0, 1.0], [-a * c * h * h, -(a + c) * h]])
    block = np.zeros((4, 4))
    block[:2, :2] = -a_tilde
    block[1, 3] = 0.5  # the noise block B B^T / 2 with B = [0, 1]
    block[2:, 2:] = a_tilde.T
    expm = scipy.linalg.expm(block)
    phi_tilde = expm[2:, 2:].T
    q_tilde = phi_tilde @ expm[:2, 2:]
    scale = np.array([1.0, 1.0 / h])  # x = diag(scale) [z, h v]
    phi = phi_tilde * scale[:, None] / scale[None, :]
    q = b * b * h**3 * q_tilde * np.outer(scale, scale)
    return phi, q


# ----------------------------------------------------------------------------- compiled stream

@njit(cache=True, inline="always")
def _splitmix64_mix(z: np.uint64) -> np.uint64:
    """splitmix64's output function (a bijection of uint64 with good avalanche)."""
    z = (z ^ (z >> _SHIFT30)) * _MIX1
    z = (z ^ (z >> _SHIFT27)) * _MIX2
    return z ^ (z >> _SHIFT31)


@njit(cache=True, inline="always")
def _irwin_hall4(word: np.uint64) -> float:
    """The four 16-bit fields u of ``word``, each as (u + 0.5) / 65536, summed, centred and
    scaled to unit variance: an Irwin-Hall(4) deviate (mean 0, variance 1 - 2.3e-10)."""
    pairs = (word & _LOW16_PAIRS) + ((word >> _SHIFT16) & _LOW16_PAIRS)  # two 32-bit sums
    fields = (pairs + (pairs >> _SHIFT32)) & _LOW32
    return np.int64(fields) * _FIELD_SCALE + _FIELD_OFFSET


@njit(cache=True, inline="always")
def road_noise(key: np.uint64, index: int) -> tuple[float, float]:
    """The two unit-variance deviates of sample ``index`` (>= 0) of stream ``key`` (uint64).

    Counter-based: word_k = splitmix64_mix(key + (2 index + k) * 0x9E3779B97F4A7C15) for
    k = 0, 1 (wrapping uint64 arithmetic), each word turned into an Irwin-Hall(4) deviate.
    Branch-free, so that a loop over cars vectorises.
    """
    base = np.uint64(key) + _TWO * np.uint64(index) * _GOLDEN
    return _irwin_hall4(_splitmix64_mix(base)), _irwin_hall4(_splitmix64_mix(base + _GOLDEN))


@njit(cache=True, inline="always")
def road_filter_step(height: float, velocity: float, coefficients: NDArray[np.float64],
                     car: int, key: np.uint64, index: int) -> tuple[float, float]:
    """Road height [m] and velocity [m/s] one step after (``height``, ``velocity``):
    Phi x + L xi with xi = road_noise(key, index), the packed coefficients in column ``car``
    of a (N_FILTER_COEFFS, n) array (batch last, read in place, so that the kernel's loop over
    cars vectorises). Grid point j >= 1 is the step from grid point j - 1 with index j - 1."""
    xi0, xi1 = road_noise(key, index)
    new_height = (coefficients[PHI00, car] * height + coefficients[PHI01, car] * velocity
                  + coefficients[L00, car] * xi0)
    new_velocity = (coefficients[PHI10, car] * height + coefficients[PHI11, car] * velocity
                    + coefficients[L10, car] * xi0 + coefficients[L11, car] * xi1)
    return new_height, new_velocity


@njit(cache=True)
def generate_filtered(coefficients: NDArray[np.float64], key: np.uint64, height0: float,
                      velocity0: float, n: int, out: NDArray[np.float64]) -> None:
    """Fill ``out[:, :n]`` (shape (2, >= n)) with the heights [m] and velocities [m/s] of
    stream ``key`` at grid points 0 .. n - 1, starting from (``height0``, ``velocity0``);
    ``coefficients`` is one road's packed (N_FILTER_COEFFS,) vector."""
    if out.ndim != 2 or out.shape[0] != 2 or out.shape[1] < n:
        raise ValueError("out must have shape (2, m) with m >= n")
    key = np.uint64(key)
    packed = coefficients.reshape(N_FILTER_COEFFS, 1)
    height, velocity = height0, velocity0
    for j in range(n):
        out[0, j] = height
        out[1, j] = velocity
        height, velocity = road_filter_step(height, velocity, packed, 0, key, j)
