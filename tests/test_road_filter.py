"""Tests of the shaping-filter ISO 8608 road: exact discretisation, spectrum, statistics of long
realisations, the counter-based noise stream, the interpolated realisation and validation.

Statistical tolerances are 5 standard errors, each derived below from the model's exact
autocovariance (never fitted to the data); with the seeds fixed the tests are deterministic.
"""

from __future__ import annotations

import math
import pickle
from collections.abc import Iterator

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.linalg import expm, solve_continuous_lyapunov
from scipy.signal import get_window, welch

from mr_suspension_env.road_filter import (
    L00, L10, L11, N_FILTER_COEFFS, PHI00, PHI01, PHI10, PHI11, drift_matrix, filter_psd,
    generate_filtered, road_filter_step, road_noise, shaping_filter, stationary_covariance,
)
from mr_suspension_env.roads import (
    DEFAULT_SAMPLE_INTERVAL, ISO8608, ISO8608_N0, FilteredNoiseRoad, HarmonicRoad, Sine,
    make_road,
)

ROAD = ISO8608("C", 20.0)
A, B, C = ROAD.filter_constants  # [1/s], [m/s^1.5], [1/s]
H = DEFAULT_SAMPLE_INTERVAL  # [s]
P_INF = stationary_covariance(A, B, C)
TWO_PI = 2.0 * math.pi
SIGMAS = 5.0  # tolerance of every statistical check, in standard errors


def rng(seed: int = 0) -> np.random.Generator:
    return np.random.default_rng(seed)


def unpack(coefficients: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Phi and L (lower triangular) from the packed layout."""
    phi = np.array([[coefficients[PHI00], coefficients[PHI01]],
                    [coefficients[PHI10], coefficients[PHI11]]])
    chol = np.array([[coefficients[L00], 0.0], [coefficients[L10], coefficients[L11]]])
    return phi, chol


def closed_form_expm(t: float) -> np.ndarray:
    """e^{A t} from the eigenvalues -a, -c of A."""
    ea, ec = math.exp(-A * t), math.exp(-C * t)
    return np.array([[C * ea - A * ec, ea - ec],
                     [-A * C * (ea - ec), C * ec - A * ea]]) / (C - A)


def height_correlation(lags: np.ndarray) -> np.ndarray:
    """rho_z(m h) = R_z / R_z(0), R_z(tau) = P00 (c e^{-a|tau|} - a e^{-c|tau|}) / (c - a).

    Exact on the grid too: the discretisation is exact, so the samples have the continuous
    process's covariance.
    """
    tau = np.abs(lags) * H
    return (C * np.exp(-A * tau) - A * np.exp(-C * tau)) / (C - A)


def velocity_correlation(lags: np.ndarray) -> np.ndarray:
    """rho_v = -R_z'' / (a c P00) = (c e^{-c|tau|} - a e^{-a|tau|}) / (c - a)."""
    tau = np.abs(lags) * H
    return (C * np.exp(-C * tau) - A * np.exp(-A * tau)) / (C - A)


ALL_LAGS = np.arange(-math.ceil(40.0 / (A * H)), math.ceil(40.0 / (A * H)) + 1)  # e^-40 tails


def irwin_hall_excess_kurtosis() -> np.ndarray:
    """Excess kurtosis of the stationary (z, v): -0.3 sum g^4 / (sum g^2)^2, g the responses of
    z (or v) to each Irwin-Hall(4) deviate (excess kurtosis -6 / (5 * 4) = -0.3) of the past,
    g_k = (Phi^k L)[row], Phi^k from the eigen-decomposition of Phi."""
    phi, chol = unpack(ROAD.filter_coefficients(H))
    eigenvalues, vectors = np.linalg.eig(phi)
    powers = eigenvalues[None, :] ** np.arange(ALL_LAGS[-1])[:, None]
    g = np.einsum("ij,kj,jl->kil", vectors, powers, np.linalg.solve(vectors, chol))
    return -0.3 * np.sum(g**4, axis=(0, 2)) / np.sum(g**2, axis=(0, 2)) ** 2


def streams(count: int, duration: float, seed: int) -> Iterator[np.ndarray]:
    """``count`` independent (2, n) realisations [m, m/s] on the grid H, in one reused buffer
    (consume each before asking for the next)."""
    generator = rng(seed)
    coefficients = ROAD.filter_coefficients(H)
    values = np.empty((2, round(duration / H)))
    for _ in range(count):
        key, z0, v0 = ROAD.filter_start(generator)
        generate_filtered(coefficients, np.uint64(key), z0, v0, values.shape[1], values)
        yield values


def noise(key: int, n: int) -> np.ndarray:
    """(2, n) deviates road_noise(key, j), j = 0 .. n - 1: the stream through Phi = 0, L = I."""
    values = np.empty((2, n + 1))
    identity = np.array([0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 1.0])
    generate_filtered(identity, np.uint64(key), 0.0, 0.0, n + 1, values)
    return values[:, 1:]


# ----------------------------------------------------------------------------- continuous model

def test_constants_and_layout() -> None:
    a, b, c = shaping_filter(20.0, 256e-6, 0.011, 2.83)
    assert (a, b, c) == (A, B, C)
    assert a == pytest.approx(TWO_PI * 0.011 * 20.0, rel=1e-15)
    assert c == pytest.approx(TWO_PI * 2.83 * 20.0, rel=1e-15)
    assert b == pytest.approx(TWO_PI * 0.1 * c * math.sqrt(256e-6 * 20.0), rel=1e-15)
    assert N_FILTER_COEFFS == 7
    assert (PHI00, PHI01, PHI10, PHI11, L00, L10, L11) == tuple(range(7))
    coefficients = ROAD.filter_coefficients(H)
    assert coefficients.shape == (7,) and coefficients.dtype == np.float64
    assert not coefficients.flags.writeable
    # cached per (road, h): an equal road shares the entry, another h does not
    assert ISO8608("c").filter_coefficients(0.0005) is coefficients
    assert ROAD.filter_coefficients(0.001) is not coefficients


@pytest.mark.parametrize("h", [1e-5, H, 0.01, 0.5])  # 0, 0, 3 and 9 doublings
def test_phi_matches_closed_form(h: float) -> None:
    phi, _ = unpack(ROAD.filter_coefficients(h))
    exact = closed_form_expm(h)
    # entrywise relative accuracy; each doubling of a long step adds a few ulps
    np.testing.assert_allclose(phi, exact, rtol=1e-13, atol=0)
    np.testing.assert_allclose(phi, expm(drift_matrix(A, C) * h), rtol=1e-12, atol=0)


@pytest.mark.parametrize("h", [1e-5, H, 0.01, 0.5])
def test_q_matches_quadrature_of_the_integral(h: float) -> None:
    _, chol = unpack(ROAD.filter_coefficients(h))
    q = chol @ chol.T
    impulse = lambda s: closed_form_expm(s) @ np.array([0.0, B])  # noqa: E731  e^{As} B

    def entry(i: int, j: int) -> float:
        value, _ = quad(lambda s: impulse(s)[i] * impulse(s)[j] / 2.0, 0.0, h,
                        epsabs=0.0, epsrel=1e-13, limit=200)
        return value

    numeric = np.array([[entry(i, j) for j in range(2)] for i in range(2)])
    scale = np.sqrt(np.outer(np.diag(numeric), np.diag(numeric)))
    np.testing.assert_allclose(q / scale, numeric / scale, rtol=0, atol=1e-12)
    # and the stationary covariance is preserved by the step: P = Phi P Phi^T + Q
    phi, _ = unpack(ROAD.filter_coefficients(h))
    np.testing.assert_allclose(phi @ P_INF @ phi.T + q, P_INF, rtol=0,
                               atol=1e-13 * np.max(P_INF))


def test_stationary_covariance_solves_lyapunov() -> None:
    b_vec = np.array([[0.0], [B]])
    numeric = solve_continuous_lyapunov(drift_matrix(A, C), -b_vec @ b_vec.T / 2.0)
    scale = np.sqrt(np.outer(np.diag(P_INF), np.diag(P_INF)))
    np.testing.assert_allclose(numeric / scale, P_INF / scale, rtol=0, atol=1e-11)
    assert ROAD.variance() == P_INF[0, 0]
    # in ISO terms: (pi / 2) Gd(n0) n0^2 n_max / (n_min (n_min + n_max)), about 19 mm RMS
    iso = math.pi / 2 * ROAD.gd_n0 * ISO8608_N0**2 * 2.83 / (0.011 * (0.011 + 2.83))
    assert ROAD.variance() == pytest.approx(iso, rel=1e-13)
    harmonic = ISO8608("C", 20.0, method="harmonic").variance()
    assert ROAD.variance() / harmonic == pytest.approx(math.pi / 2 / (1 - (0.011 / 2.83) ** 2),
                                                       rel=1e-13)


def test_psd_has_the_iso_slope_inside_the_band() -> None:
    f = np.geomspace(1e-3, 1e3, 2001)
    w = TWO_PI * f
    iso = ROAD.gd_n0 * ISO8608_N0**2 * ROAD.speed / f**2  # Gd(f / V) / V, waviness 2
    ratio = ROAD.temporal_psd(f) / iso
    np.testing.assert_array_equal(ROAD.temporal_psd(f), filter_psd(f, A, B, C))
    np.testing.assert_allclose(ratio, 1.0 / ((1.0 + (A / w) ** 2) * (1.0 + (w / C) ** 2)),
                               rtol=1e-13)
    # On [10 a, c / 10] the deficit is largest at the ends: 1 % from the nearer corner times
    # 1 + 100 (a / c)^2 = 1.0015 from the farther one, so ISO's slope holds within 1.14 %
    # there (within 1 % only on a slightly narrower band).
    inside = (w >= 10.0 * A) & (w <= C / 10.0)
    worst = 1.0 - 1.0 / (1.01 * (1.0 + 100.0 * (A / C) ** 2))
    assert np.all(ratio[inside] <= 1.0) and np.all(1.0 - ratio[inside] <= worst + 1e-12)
    assert worst < 0.0114
    variance, _ = quad(lambda x: float(filter_psd(x, A, B, C)), 0.0, np.inf, epsabs=0.0,
                       epsrel=1e-12, limit=500)
    assert variance == pytest.approx(P_INF[0, 0], rel=1e-10)


# ----------------------------------------------------------------------------- long realisations

def expected_welch(nperseg: int) -> tuple[np.ndarray, np.ndarray]:
    """Frequencies [Hz] and the EXPECTED one-sided Welch estimate [m^2/Hz] (Hann, no detrend)
    of the sampled road: E|sum_n w_n z_n e^{-i 2 pi k n / N}|^2 = sum_m r_w(m) R_z(m h)
    e^{-i 2 pi k m / N}, r_w the window's autocorrelation. It contains the window's leakage and
    all aliasing exactly, so only statistical scatter separates it from a measurement."""
    window = get_window("hann", nperseg)
    spectrum = np.abs(np.fft.rfft(window, 2 * nperseg)) ** 2
    r_w = np.fft.irfft(spectrum, 2 * nperseg)[:nperseg + 1]  # lags 0 .. N (r_w(N) = 0)
    weighted = P_INF[0, 0] * height_correlation(np.arange(nperseg + 1)) * r_w
    folded = weighted[:nperseg].copy()
    folded[1:] += weighted[nperseg - 1:0:-1]  # negative lags m - N, wrapped onto m
    psd = 2.0 * H * np.fft.rfft(folded).real / np.sum(window**2)
    psd[0] /= 2.0
    psd[-1] /= 2.0
    return np.fft.rfftfreq(nperseg, H), psd


def test_welch_psd_matches_the_analytic_psd() -> None:
    nperseg, count, duration = 2**15, 2, 2000.0
    f, expected = expected_welch(nperseg)
    measured = np.zeros_like(expected)
    for values in streams(count, duration, seed=21):
        measured += welch(values[0], fs=1.0 / H, window="hann", nperseg=nperseg,
                          detrend=False)[1] / count
    segments = count * (2 * round(duration / H) // nperseg - 1)
    analytic = filter_psd(f, A, B, C)
    # Half-octave bands from 0.177 Hz (the 3rd bin) to 256 Hz, bin ratios averaged. Per
    # bin, Welch with Hann at 50 % overlap has var / mean^2 = (1 + 2 * 0.167^2) / K = 1.056 / K
    # over K segments; neighbouring Hann bins are correlated (4/9 adjacent, 1/36 next), so the
    # mean of M bins has var = 1.056 (1 + 8/9 + 1/18) / (K M) = 2.05 / (K M).
    edges = 0.125 * 2.0 ** (np.arange(1, 23) / 2.0)
    for lo, hi in zip(edges[:-1], edges[1:]):
        band = (f >= lo) & (f < hi)
        standard_error = math.sqrt(2.05 / (segments * np.count_nonzero(band)))
        ratio = np.mean(measured[band] / expected[band])
        assert abs(ratio - 1.0) <= SIGMAS * standard_error, (lo, ratio, standard_error)
        # the expectation is the analytic PSD up to Hann leakage (1.4 % at 0.25 Hz, below
        # 0.3 % from 1 Hz) and aliasing (4e-4 at 181-256 Hz, below 3e-5 under 128 Hz)
        bias = np.mean(expected[band] / analytic[band]) - 1.0
        assert abs(bias) < (0.015 if lo < 1.0 else 0.003), (lo, bias)


def test_moments_match_the_stationary_distribution() -> None:
    count, duration = 16, 2500.0
    sums = np.zeros((2, 4))  # per row z, v: sum x, x^2, x^4 and the count
    for values in streams(count, duration, seed=22):
        squares = values**2
        sums[:, 0] += values.sum(axis=1)
        sums[:, 1] += squares.sum(axis=1)
        sums[:, 2] += (squares**2).sum(axis=1)
        sums[:, 3] += values.shape[1]
    n = sums[0, 3]
    mean, mean_square, fourth = sums[:, 0] / n, sums[:, 1] / n, sums[:, 2] / n
    rho = np.stack([height_correlation(ALL_LAGS), velocity_correlation(ALL_LAGS)])
    variance = np.diag(P_INF)
    # Standard errors of the mean, mean square and kurtosis (known zero mean) of a Gaussian
    # stationary sequence, from its correlation rho(m) (the streams are independent and much
    # longer than the correlation time 1 / a = 0.7 s): var(mean) = sigma^2 sum rho / N,
    # var(mean square) = 2 sigma^4 sum rho^2 / N, var(kurtosis) = 24 sum rho^4 / N (the
    # kurtosis's influence function is He4(x / sigma), whose covariance is 24 rho^4). For the
    # height: 0.1 mm on the mean, 0.6 % on the variance, 0.015 on the kurtosis.
    se_mean = np.sqrt(variance * rho.sum(axis=1) / n)
    se_variance = np.sqrt(2.0 * (rho**2).sum(axis=1) / n)
    se_kurtosis = np.sqrt(24.0 * (rho**4).sum(axis=1) / n)
    np.testing.assert_array_less(np.abs(mean), SIGMAS * se_mean)
    np.testing.assert_array_less(np.abs(mean_square / variance - 1.0), SIGMAS * se_variance)
    # The Irwin-Hall(4) deviates leave an excess kurtosis of -1.3e-4 on the height (Gaussian to
    # within measurement) and -0.031 on the velocity, whose memory 1 / c is only 5.6 steps.
    kurtosis = fourth / mean_square**2
    excess = irwin_hall_excess_kurtosis()
    assert abs(excess[0]) < 2e-4 and -0.032 < excess[1] < -0.031
    np.testing.assert_array_less(np.abs(kurtosis - 3.0 - excess), SIGMAS * se_kurtosis)
    assert se_kurtosis[0] < 0.025  # the height test is sharp enough to see a 0.1 excess


def test_velocity_is_the_derivative_of_the_height() -> None:
    (values,) = streams(1, 2000.0, seed=23)
    z, v = values
    residual = z[1:] - z[:-1] - 0.5 * H * (v[1:] + v[:-1])  # trapezoidal rule for int v dt
    # e_j = r x_{j+1} + q x_j, r = [1, -h/2], q = [-1, -h/2], x_{j+1} = Phi x_j + L xi_j:
    # E e^2 = (r Phi + q) P (r Phi + q)^T + r L L^T r^T, within 0.3 % of the continuous-time
    # b^2 h^3 / 24 (the variance of the integral of a Brownian bridge of intensity b^2 / 2):
    # the grid velocity is the derivative of the grid height to the order h^1.5 of a process
    # driven by white noise.
    phi, chol = unpack(ROAD.filter_coefficients(H))
    r, q = np.array([1.0, -H / 2]), np.array([-1.0, -H / 2])
    u = r @ phi + q
    expected = u @ P_INF @ u + (r @ chol) @ (r @ chol)
    assert expected == pytest.approx(B**2 * H**3 / 24.0, rel=0.003)
    # The residual is white to 2e-4 (lag-1 correlation, computed from the same model), so
    # var(mean square) <= 2 sigma^4 / N (equality for Gaussian; the deviates are platykurtic).
    standard_error = math.sqrt(2.0 / residual.size)
    assert abs(np.mean(residual**2) / expected - 1.0) <= SIGMAS * standard_error
    # sharp: velocities 2 % off would fail by far
    biased = residual - 0.02 * 0.5 * H * (v[1:] + v[:-1])
    assert np.mean(biased**2) / expected - 1.0 > 3.0 * SIGMAS * standard_error


def test_start_values_are_stationary() -> None:
    generator = rng(24)
    starts = np.array([ROAD.filter_start(generator)[1:] for _ in range(20000)])
    covariance = starts.T @ starts / len(starts)
    # iid normal draws: var(sample variance) / sigma^4 = 2 / N; the correlation z0 v0 has
    # standard error 1 / sqrt(N)
    se = math.sqrt(2.0 / len(starts))
    np.testing.assert_array_less(np.abs(np.diag(covariance) / np.diag(P_INF) - 1.0), SIGMAS * se)
    correlation = covariance[0, 1] / math.sqrt(covariance[0, 0] * covariance[1, 1])
    assert abs(correlation) < SIGMAS / math.sqrt(len(starts))


# ----------------------------------------------------------------------------- noise stream

def splitmix64_reference(key: int, index: int) -> tuple[float, float]:
    """The specified deviates in Python integers (wrapping by explicit modulo 2^64)."""
    mask = 2**64 - 1
    deviates = []
    for k in (0, 1):
        z = (key + (2 * index + k) * 0x9E3779B97F4A7C15) & mask
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & mask
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & mask
        z ^= z >> 31
        fields = [((z >> (16 * q)) & 0xFFFF) for q in range(4)]
        deviates.append((sum((u + 0.5) / 65536.0 for u in fields) - 2.0) * math.sqrt(3.0))
    return deviates[0], deviates[1]


@pytest.mark.parametrize("key", [0, 1, 2**63 + 5, 2**64 - 1, 0x0123456789ABCDEF])
def test_noise_matches_the_specified_hash(key: int) -> None:
    for index in (0, 1, 7, 2**40 + 3):
        got = road_noise(np.uint64(key), index)
        # same sum of the same 16-bit fields, rounded in another order: a few ulps of sqrt(3)
        np.testing.assert_allclose(got, splitmix64_reference(key, index), rtol=0, atol=2e-15)


def test_noise_statistics() -> None:
    n = 2_000_000
    xi = noise(0x5DEECE66D, n)
    flat = xi.ravel()
    # iid: standard errors 1 / sqrt(N) for the mean and correlations; the variance's is
    # sqrt((E xi^4 - 1) / N) with E xi^4 = 3 - 6 / 20 = 2.7 for Irwin-Hall(4)
    count = flat.size
    assert abs(np.mean(flat)) < SIGMAS / math.sqrt(count)
    assert abs(np.mean(flat**2) - 1.0) < SIGMAS * math.sqrt(1.7 / count)
    fourth = np.mean(flat**4)
    assert abs(fourth - 2.7) < SIGMAS * math.sqrt((np.mean(flat**8) - fourth**2) / count)
    for row in xi:
        assert abs(np.mean(row[1:] * row[:-1])) < SIGMAS / math.sqrt(n)  # lag 1
    assert abs(np.mean(xi[0] * xi[1])) < SIGMAS / math.sqrt(n)  # the pair of one sample
    assert np.max(np.abs(flat)) <= 2.0 * math.sqrt(3.0)  # bounded support


@pytest.mark.parametrize("other", [0x5DEECE66D + 1, 0x5DEECE66D ^ (1 << 63), 2**64 - 7])
def test_keys_give_independent_streams(other: int) -> None:
    n = 1_000_000
    first, second = noise(0x5DEECE66D, n), noise(other, n)
    for lag in range(-2, 3):
        for i in range(2):
            for j in range(2):
                a = first[i, max(lag, 0):n + min(lag, 0)]
                b = second[j, max(-lag, 0):n - max(lag, 0)]
                assert abs(np.mean(a * b)) < SIGMAS / math.sqrt(n), (lag, i, j)


def test_reproducible_and_independent_realisations() -> None:
    same = [ROAD.realise(rng(7), 10.0) for _ in range(2)]
    assert same[0] == same[1] and hash(same[0]) == hash(same[1])
    assert ROAD.realise(rng(8), 10.0) != same[0]
    assert ROAD.filter_start(rng(7)) == ROAD.filter_start(rng(7))
    # two streams' heights: var(correlation) = sum rho_z^2 / N, a standard error of 1.9 %
    pair = streams(2, 2000.0, seed=25)
    z1 = next(pair)[0].copy()
    z2 = next(pair)[0]
    correlation = np.mean(z1 * z2) / math.sqrt(np.mean(z1**2) * np.mean(z2**2))
    standard_error = math.sqrt(np.sum(height_correlation(ALL_LAGS) ** 2) / z1.size)
    assert abs(correlation) < SIGMAS * standard_error


# ----------------------------------------------------------------------------- stream conventions

def test_realise_is_the_kernel_stream() -> None:
    duration = 1.0
    real = ROAD.realise(rng(3), duration)
    assert isinstance(real, FilteredNoiseRoad) and real.sample_interval == H
    assert real.heights.size == math.ceil(duration / H) + 2 and real.end_time > duration
    key, height, velocity = ROAD.filter_start(rng(3))  # the same draws, in the same order
    coefficients = ROAD.filter_coefficients(H)
    # a batch holds one road's packed coefficients per column; this car's is column 1
    batch = np.stack([ISO8608("A", 30.0).filter_coefficients(H), coefficients], axis=1)
    for j in range(50):  # grid point j + 1 is the step from j with index j
        assert (real.heights[j], real.velocities[j]) == (height, velocity)
        height, velocity = road_filter_step(height, velocity, batch, 1, np.uint64(key), j)
    out = np.empty((2, 10))
    generate_filtered(coefficients, np.uint64(key), 0.5, -0.1, 10, out)
    assert tuple(out[:, 0]) == (0.5, -0.1)
    coarse = ROAD.realise(rng(3), duration, sample_interval=0.01)
    assert coarse.sample_interval == 0.01 and coarse.heights.size == 102
    assert coarse.heights[0] == real.heights[0]  # the same start, another grid


def test_harmonic_method_and_deterministic_roads_ignore_the_grid() -> None:
    harmonic = ISO8608("C", 20.0, method="harmonic")
    real = harmonic.realise(rng(0), 10.0)
    assert isinstance(real, HarmonicRoad)
    assert harmonic.realise(rng(0), 10.0, sample_interval=0.123) == real
    # today's draws: uniform phases, one per harmonic of the band, straight from the generator
    np.testing.assert_array_equal(real.phases, rng(0).uniform(0.0, TWO_PI, real.phases.size))
    sine = Sine(0.01, 1.0)
    assert sine.realise(None, 1.0, sample_interval=0.01) is sine
    assert make_road("iso-C").method == "filter" and ROAD.method == "filter"
    assert ROAD != harmonic and hash(ROAD) != hash(harmonic)
    np.testing.assert_array_equal(harmonic.temporal_psd([0.1, 100.0]), 0.0)  # band-limited


# ----------------------------------------------------------------------------- interpolation

@pytest.fixture(scope="module")
def short() -> FilteredNoiseRoad:
    return ROAD.realise(rng(5), 2.0)


def test_interpolant_is_exact_on_the_grid(short: FilteredNoiseRoad) -> None:
    grid = np.arange(short.heights.size) * H
    # t / h is j to within 2 eps j (j <= 4000), an offset of at most 2e-12 steps: rounding only
    np.testing.assert_allclose(short.height(grid), short.heights, rtol=0, atol=1e-15)
    np.testing.assert_allclose(short.velocity(grid), short.velocities, rtol=0, atol=1e-10)
    z, v = short.sample(0.0, H, short.heights.size)  # on the grid: the stored values
    np.testing.assert_array_equal(z, short.heights)
    np.testing.assert_array_equal(v, short.velocities)
    z, v = short.sample(0.1, 4 * H, 100)  # 0.1 s = 200 h (to rounding), every 4th point
    np.testing.assert_array_equal(z, short.heights[200:600:4])
    np.testing.assert_array_equal(v, short.velocities[200:600:4])
    t = 0.1003 + 0.0007 * np.arange(20)  # off the grid: interpolated
    z, v = short.sample(0.1003, 0.0007, 20)
    np.testing.assert_array_equal(z, short.height(t))
    np.testing.assert_array_equal(v, short.velocity(t))
    assert short.height(np.zeros((3, 4))).shape == (3, 4) and short.height(0.5).shape == ()


def test_interpolated_velocity_is_the_derivative(short: FilteredNoiseRoad) -> None:
    u = rng(6).uniform(0.0, short.heights.size - 1.0, 500)
    u = u[np.abs(u - np.rint(u)) > 0.01]  # away from the knots, where z'' jumps
    t, step = u * H, 1e-3 * H
    fd = (short.height(t + step) - short.height(t - step)) / (2.0 * step)
    # Cubic on each segment: z''' = 6 c3 / h^3, so the central difference is z' + step^2 z''' / 6
    # exactly, up to rounding: the times t +- step carry eps t each (a height error of v eps t),
    # the heights eps |z| each, divided by 2 step; a factor 2 covers the evaluation itself.
    j = np.floor(u).astype(int)
    hv0, hv1 = H * short.velocities[j], H * short.velocities[j + 1]
    c3 = -2.0 * (short.heights[j + 1] - short.heights[j]) + hv0 + hv1
    truncation = step**2 * (6.0 * c3 / H**3) / 6.0
    velocity = short.velocity(t)
    eps = np.finfo(float).eps
    rounding = 2.0 * eps * (t * np.abs(velocity) + np.max(np.abs(short.heights))) / step
    assert np.max(rounding) < 1e-8 * np.max(np.abs(short.velocities))  # a sharp check
    assert np.all(np.abs(fd - truncation - velocity) <= rounding)
    # C1 at the knots: both one-sided limits of the velocity are the grid velocity
    knots = np.arange(1, 100)
    for side in (-1e-9, 1e-9):
        np.testing.assert_allclose(short.velocity((knots + side) * H), short.velocities[knots],
                                   rtol=0, atol=1e-6 * np.max(np.abs(short.velocities)))


def test_pickle_round_trip(short: FilteredNoiseRoad) -> None:
    copy = pickle.loads(pickle.dumps(short))
    assert copy == short and hash(copy) == hash(short)
    t = np.linspace(0.0, 2.0, 77)
    np.testing.assert_array_equal(copy.height(t), short.height(t))
    assert not copy.heights.flags.writeable and not copy.velocities.flags.writeable
    with pytest.raises(ValueError):
        short.heights[0] = 1.0
    with pytest.raises(AttributeError):
        short.sample_interval = 1.0  # type: ignore[misc]
    road = ISO8608("d", 15.0, method="harmonic")
    assert pickle.loads(pickle.dumps(road)) == road


# ----------------------------------------------------------------------------- bad input

@pytest.mark.parametrize(("factory", "error", "match"), [
    (lambda: ISO8608(method="fft"), ValueError, r"method must be one of \('filter', 'harmonic'\)"),
    (lambda: ISO8608(method=None), TypeError, "method must be a str"),
    (lambda: ISO8608(waviness=2.5), ValueError, 'waviness 2.5 .* use method="harmonic"'),
    (lambda: ROAD.filter_coefficients(0.0), ValueError, "h must be > 0"),
    (lambda: ROAD.filter_coefficients(-1e-3), ValueError, "h must be > 0"),
    (lambda: ROAD.filter_coefficients(math.nan), ValueError, "h must be finite"),
    (lambda: ROAD.realise(rng(), 1.0, sample_interval=0.0), ValueError, "sample_interval"),
    (lambda: ROAD.realise(rng(), 0.0), ValueError, "duration"),
    (lambda: ROAD.realise(None, 1.0), TypeError, "rng"),
    (lambda: ROAD.filter_start(42), TypeError, "rng"),
    (lambda: ISO8608(method="harmonic").filter_start(rng()), ValueError, 'needs method="filter"'),
    (lambda: ISO8608(method="harmonic").filter_coefficients(H), ValueError, "needs method"),
    (lambda: FilteredNoiseRoad([0.0], [0.0], H), ValueError, "heights"),
    (lambda: FilteredNoiseRoad([0.0, 1.0, 2.0], [0.0, 1.0], H), ValueError, "same length"),
    (lambda: FilteredNoiseRoad([0.0, 1.0], [0.0, 1.0], 0.0), ValueError, "sample_interval"),
    (lambda: generate_filtered(ROAD.filter_coefficients(H), np.uint64(1), 0.0, 0.0, 5,
                               np.empty((2, 4))), ValueError, "out must have shape"),
])
def test_bad_arguments(factory, error: type[Exception], match: str) -> None:
    with pytest.raises(error, match=match):
        factory()


@pytest.mark.parametrize("call", [
    lambda r: r.height(-0.01),
    lambda r: r.height(r.end_time + 1e-6),
    lambda r: r.velocity([0.0, 100.0]),
    lambda r: r.height(math.nan),
    lambda r: r.sample(0.0, H, r.heights.size + 1),  # on the grid, one sample too many
    lambda r: r.sample(-H, H, 3),
    lambda r: r.sample(0.0, 1.1 * H, r.heights.size),  # off the grid, past the end
])
def test_times_outside_the_span_raise(short: FilteredNoiseRoad, call) -> None:
    with pytest.raises(ValueError, match="outside the generated span"):
        call(short)
