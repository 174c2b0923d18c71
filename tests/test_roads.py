"""Tests of mr_suspension_env.roads: closed forms, derivatives, ISO 8608 statistics, validation."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.signal import welch

from mr_suspension_env.roads import (
    ISO8608, ISO8608_CLASS_GD, ISO8608_N0, Bump, Chirp, FromSamples, HarmonicRoad, Road,
    RoadRealisation, Sine, Step, make_road,
)

EPS = np.finfo(np.float64).eps
TWO_PI = 2.0 * math.pi


def rng(seed: int = 0) -> np.random.Generator:
    return np.random.default_rng(seed)


# ----------------------------------------------------------------------------- closed forms

def test_sine_closed_form() -> None:
    road = Sine(amplitude=0.02, frequency=1.5)
    assert road.height(1.0 / 6.0) == pytest.approx(0.02, rel=1e-14)  # quarter period 1 / (4 f)
    assert road.velocity(0.0) == pytest.approx(0.02 * TWO_PI * 1.5, rel=1e-14)
    assert Sine(0.02, 1.5, phase=math.pi / 2).height(0.0) == pytest.approx(0.02, rel=1e-14)


def test_chirp_linear_closed_form() -> None:
    # f0 = 1, f1 = 5, T = 2: f(t) = 1 + 2 t, theta(t) = 2 pi (t + t^2).
    road = Chirp(amplitude=0.01, f_start=1.0, f_end=5.0, sweep_time=2.0, method="linear")
    assert road.height(0.5) == pytest.approx(-0.01, rel=1e-12)  # theta = 1.5 pi
    assert road.height(1.0) == pytest.approx(0.0, abs=1e-15)  # theta = 4 pi
    assert road.velocity(1.0) == pytest.approx(0.01 * TWO_PI * 3.0, rel=1e-12)
    # after the sweep it keeps f_end = 5 Hz: theta(T) = 12 pi, a quarter period later sin = 1
    assert road.height(2.05) == pytest.approx(0.01, rel=1e-12)
    assert road.velocity(2.0) == pytest.approx(0.01 * TWO_PI * 5.0, rel=1e-12)
    # before t = 0 it continues at f_start = 1 Hz
    assert road.height(-0.25) == pytest.approx(-0.01, rel=1e-12)


def test_chirp_logarithmic_closed_form() -> None:
    # f0 = 1, f1 = 4, T = 2: f(t) = 2^t, theta(t) = 2 pi (2^t - 1) / ln 2.
    road = Chirp(amplitude=0.01, f_start=1.0, f_end=4.0, sweep_time=2.0)
    theta1 = TWO_PI / math.log(2.0)
    assert road.height(1.0) == pytest.approx(0.01 * math.sin(theta1), rel=1e-12)
    assert road.velocity(1.0) == pytest.approx(0.01 * TWO_PI * 2.0 * math.cos(theta1), rel=1e-12)
    theta_end = TWO_PI * 3.0 / math.log(2.0)
    assert road.height(2.0 + 1.0 / 16.0) == pytest.approx(0.01 * math.cos(theta_end), rel=1e-12)
    # equal start and end frequencies: a pure sine
    t = np.linspace(-1.0, 3.0, 101)
    np.testing.assert_allclose(Chirp(0.01, 2.0, 2.0, 1.0).height(t),
                               0.01 * np.sin(TWO_PI * 2.0 * t), rtol=0, atol=1e-15)


def test_bump_closed_form() -> None:
    # starts at x0 / V = 0.5 s, ends at 0.55 s, centre 0.525 s
    road = Bump(height=0.05, length=0.5, speed=10.0, start_distance=5.0)
    assert road.height(0.525) == pytest.approx(0.05, rel=1e-12)  # peak = height at the centre
    assert road.height(0.5125) == pytest.approx(0.025, rel=1e-12)  # quarter: (1 - cos(pi/2)) / 2
    assert road.velocity(0.5125) == pytest.approx(math.pi, rel=1e-12)  # h pi V / L = pi m/s
    assert road.velocity(0.525) == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_array_equal(road.height([0.0, 0.49, 0.56, 10.0]), 0.0)
    assert (road.start_time, road.end_time) == pytest.approx((0.5, 0.55))
    assert Bump(height=-0.03).height(0.525) == pytest.approx(-0.03, rel=1e-12)  # pothole


def test_step_closed_form() -> None:
    road = Step(height=0.05, time=1.0, rise_time=0.2)
    np.testing.assert_allclose(road.height([0.5, 1.0, 1.1, 1.2, 2.0]),
                               [0.0, 0.0, 0.025, 0.05, 0.05], rtol=1e-12, atol=1e-17)
    assert road.velocity(1.1) == pytest.approx(0.025 * math.pi / 0.2, rel=1e-12)
    np.testing.assert_array_equal(road.velocity([0.5, 1.5]), 0.0)
    sharp = Step(height=-0.02, time=1.0)
    np.testing.assert_array_equal(sharp.height([0.999, 1.0, 3.0]), [0.0, -0.02, -0.02])
    np.testing.assert_array_equal(sharp.velocity([0.999, 1.0, 3.0]), 0.0)


# ----------------------------------------------------------------------------- velocity = dz/dt

def _harmonic_case() -> tuple[RoadRealisation, np.ndarray, float, float]:
    road = ISO8608("C", 20.0, method="harmonic").realise(rng(3), 10.0)
    assert isinstance(road, HarmonicRoad) and road.period == 10.0
    omega = TWO_PI * road.frequencies
    m3 = float(np.sum(road.amplitudes * omega**3))  # |z'''| <= sum A w^3
    z_err = EPS * float(np.sum(road.amplitudes * (2.0 + omega * road.period)))  # phase rounding
    return road, rng(4).uniform(0.0, 10.0, 200), m3, z_err


def _fd_cases() -> dict[str, tuple[RoadRealisation, np.ndarray, float, float]]:
    """road, times away from kinks, bound on |z'''| [m/s^3], bound on height rounding [m]."""
    times = rng(1).uniform(0.0, 30.0, 400)
    sine = Sine(0.02, 1.5, 0.3)
    w = TWO_PI * 1.5
    chirps = {}
    for method in ("linear", "logarithmic"):
        ch = Chirp(0.01, 0.5, 20.0, 20.0, method)
        th1 = TWO_PI * 20.0  # max theta'
        ln_k = math.log(40.0)
        th2 = TWO_PI * (19.5 / 20.0 if method == "linear" else 20.0 * ln_k / 20.0)
        th3 = 0.0 if method == "linear" else TWO_PI * 20.0 * (ln_k / 20.0) ** 2
        away = times[(np.abs(times) > 1e-3) & (np.abs(times - 20.0) > 1e-3)]  # theta'' jumps
        chirps[method] = (ch, away, 0.01 * (th3 + 3 * th1 * th2 + th1**3),
                          EPS * 0.01 * (2.0 + th1 * 30.0))
    bump = Bump(0.05, 0.5, 10.0, 5.0)
    bt = np.linspace(0.4, 0.65, 301)
    bt = bt[(np.abs(bt - 0.5) > 1e-3) & (np.abs(bt - 0.55) > 1e-3)]  # z'' jumps at the ends
    wb = TWO_PI * 10.0 / 0.5
    step = Step(0.05, 1.0, 0.2)
    st = np.linspace(0.5, 1.5, 301)
    st = st[(np.abs(st - 1.0) > 1e-3) & (np.abs(st - 1.2) > 1e-3)]
    ws = math.pi / 0.2
    sharp = Step(0.05, 1.0)
    samples = FromSamples([0.0, 1.0, 2.5, 4.0], [0.0, 0.02, -0.01, 0.005], speed=5.0)
    xt = np.linspace(-0.5, 1.5, 401)
    xt = xt[np.min(np.abs(5.0 * xt[:, None] - samples.distance[None, :]), axis=1) > 1e-2]
    return {
        "sine": (sine, times, 0.02 * w**3, EPS * 0.02 * (2.0 + w * 30.0 + 0.3)),
        "chirp-linear": chirps["linear"],
        "chirp-log": chirps["logarithmic"],
        "bump": (bump, bt, 0.025 * wb**3, EPS * 0.05 * (2.0 + wb * 0.65)),
        "step-smooth": (step, st, 0.025 * ws**3, EPS * 0.05 * (2.0 + ws * 1.5)),
        "step-sharp": (sharp, st, 0.0, 0.0),
        "from-samples": (samples, xt, 0.0, 4 * EPS * 0.02 * 20.0),
        "iso-harmonic": _harmonic_case(),
    }


@pytest.mark.parametrize("name", list(_fd_cases()))
def test_velocity_is_derivative_of_height(name: str) -> None:
    road, t, m3, z_err = _fd_cases()[name]
    h = 1e-5  # [s]; closer than 1e-3 s to a kink was excluded above, so the stencil is smooth
    fd = (road.height(t + h) - road.height(t - h)) / (2.0 * h)
    v = road.velocity(t)
    # central difference error: truncation h^2/6 max|z'''| plus rounding 2 z_err / (2 h);
    # a factor 4 on the rounding covers the few extra ulps of the evaluation itself
    tol = h**2 / 6.0 * m3 + 4.0 * z_err / h + 1e-15
    if name != "step-sharp":
        assert tol < 1e-3 * np.max(np.abs(v))  # the test is sharp: a wrong velocity would fail
    assert np.max(np.abs(fd - v)) <= tol


# ----------------------------------------------------------------------------- ISO 8608

def test_class_table_and_psd_values() -> None:
    assert ISO8608_CLASS_GD == {c: 16e-6 * 4**k for k, c in enumerate("ABCDEFGH")}
    road = ISO8608("c", speed=20.0, method="harmonic")
    assert road.road_class == "C" and road.gd_n0 == 256e-6
    assert road.displacement_psd(0.1) == pytest.approx(256e-6, rel=1e-14)
    assert road.displacement_psd(0.2) == pytest.approx(64e-6, rel=1e-14)  # (n/n0)^-2
    # f = 2 Hz at 20 m/s is n = 0.1 cycles/m: G = Gd(n0) / V
    assert road.temporal_psd(2.0) == pytest.approx(256e-6 / 20.0, rel=1e-14)
    np.testing.assert_array_equal(road.temporal_psd([0.0, 0.2, 57.0, 1e3]), 0.0)  # out of band
    assert road.frequency_band == pytest.approx((0.22, 56.6))


@pytest.mark.parametrize(("road_class", "speed", "seed"),
                         [("A", 10.0, 11), ("C", 10.0, 12), ("E", 10.0, 13),
                          ("A", 30.0, 14), ("C", 30.0, 15), ("E", 30.0, 16)])
def test_welch_psd_matches_iso_in_octave_bands(road_class: str, speed: float, seed: int) -> None:
    road = ISO8608(road_class, speed, method="harmonic")
    fs, duration = 256.0, 2000.0  # fs > 2 n_max V for V <= 30 m/s; M = 512000 exactly
    z, _ = road.realise(rng(seed), duration).sample(0.0, 1.0 / fs, int(duration * fs))
    f, psd = welch(z, fs=fs, nperseg=4096)  # one-sided, Hann, 50 % overlap, 0.0625 Hz bins
    lo, hi = road.frequency_band
    # Compared: band-MEAN PSD over the Welch bins of each octave [fb, 2 fb), against the mean of
    # G(f) at the same bins. Octaves start at 1 Hz, lie at least 2x above the lower and 1.5x
    # below the upper band edge (no edge leakage). Tolerance 10 %: even for a Gaussian road the
    # narrowest octave (1 Hz wide) averages 16 bins of ~470 degrees of freedom each (249
    # segments), about 5000 in all for 16 / 1.5 independent bins, i.e. a relative standard
    # error sqrt(2 / 5000) = 2 %; harmonic superposition has exact amplitudes, so the scatter
    # is smaller still (0.6 % measured over 40 seeds), and the Hann leakage bias at 1 Hz is
    # 0.3 %. 10 % is therefore > 5 standard errors, while a PSD off by the factor 2 of the
    # upper-limit convention (or a sqrt(2) amplitude error) fails by far.
    fb, checked = 1.0, 0
    while 2.0 * fb <= hi / 1.5:
        if fb >= 2.0 * lo:
            band = (f >= fb) & (f < 2.0 * fb)
            ratio = np.mean(psd[band]) / np.mean(road.temporal_psd(f[band]))
            assert ratio == pytest.approx(1.0, abs=0.10), (fb, ratio)
            checked += 1
        fb *= 2.0
    assert checked >= 4


def test_realisation_variance_matches_band_integral() -> None:
    road = ISO8608("C", 20.0, method="harmonic")
    duration, dt = 2000.0, 1.0 / 128.0  # one full period, fs = 128 Hz > 2 * 56.6 Hz
    real = road.realise(rng(5), duration)
    z, _ = real.sample(0.0, dt, round(duration / dt))
    # Over one period, sampled above Nyquist, mean(z^2) = sum A_i^2 / 2 exactly (discrete
    # orthogonality), whatever the phases: harmonic superposition has no random variance error.
    assert np.mean(z**2) == pytest.approx(real.rms**2, rel=1e-10)
    analytic = road.gd_n0 * ISO8608_N0**2 * (1.0 / road.n_min - 1.0 / road.n_max)
    assert road.variance() == pytest.approx(analytic, rel=1e-14)
    # Each harmonic carries the power of its bin and the bins tile [n_min, n_max]: the mean
    # square over one period is the band integral up to rounding.
    assert np.mean(z**2) == pytest.approx(analytic, rel=1e-9)
    assert math.sqrt(analytic) == pytest.approx(0.0152, abs=2e-4)  # class C: about 15 mm


def test_short_slow_episode_keeps_the_band_power() -> None:
    """10 s at 36 km/h: dn = 0.01 cycles/m, the first harmonic at 0.02 > n_min = 0.011; the band
    below it still counts (lumped into the first harmonic), so the variance is the band's."""
    road = ISO8608("C", 10.0, method="harmonic")
    real = road.realise(rng(0), 10.0)
    assert real.rms**2 == pytest.approx(road.variance(), rel=1e-12)


@pytest.mark.parametrize("waviness", [1.0, 2.5])
def test_variance_other_waviness(waviness: float) -> None:
    road = ISO8608("B", 15.0, n_min=0.02, n_max=1.5, waviness=waviness, method="harmonic")
    numeric, _ = quad(lambda n: float(road.displacement_psd(n)), 0.02, 1.5, limit=200)
    assert road.variance() == pytest.approx(numeric, rel=1e-9)  # quad converges to ~1e-12


def test_same_seed_same_road_different_seed_different_road() -> None:
    road = ISO8608("D", 25.0, method="harmonic")
    a, b, c = (road.realise(rng(s), 20.0) for s in (7, 7, 8))
    assert a == b and hash(a) == hash(b)
    assert a != c
    t = np.linspace(0.0, 20.0, 1001)
    np.testing.assert_array_equal(a.height(t), b.height(t))
    assert np.max(np.abs(a.height(t) - c.height(t))) > 0.1 * a.rms
    np.testing.assert_array_equal(a.amplitudes, c.amplitudes)  # only the phases are random


def test_realisation_is_periodic() -> None:
    real = ISO8608("C", 20.0, method="harmonic").realise(rng(9), 10.0)
    t = rng(10).uniform(0.0, 10.0, 300)
    # the direct sum reduces t modulo the period exactly, so the two sides agree to rounding of
    # t + 10 (1 ulp of 20 s = 3.6e-15 s, times max |z'| ~ 1 m/s)
    np.testing.assert_allclose(real.height(t + 10.0), real.height(t), rtol=0, atol=1e-12)
    z, v = real.sample(0.0, 0.01, 3000)  # M = 1000: three periods
    np.testing.assert_array_equal(z[:1000], z[1000:2000])
    np.testing.assert_array_equal(v[:1000], v[2000:])


def test_fft_fast_path_equals_direct_summation() -> None:
    real = ISO8608("C", 20.0, method="harmonic").realise(rng(2), 10.0)
    t0, dt, n = 0.3, 0.0005, 30001  # M = 20000, n > M exercises the periodic wrap
    z, v = real.sample(t0, dt, n)
    t = t0 + dt * np.arange(n)
    zd, vd = real.height(t), real.velocity(t)
    # The FFT result is exact to ~1e-14; the direct sum carries the phase rounding
    # eps * 2 pi f_max * period ~ 4e-13 rad per term (velocity: weighted to high f), hence
    # 1e-12 of the RMS height and 5e-12 of the RMS velocity.
    assert np.max(np.abs(z - zd)) <= 1e-12 * real.rms
    assert np.max(np.abs(v - vd)) <= 5e-12 * np.sqrt(np.mean(vd**2))


@pytest.mark.parametrize("m", [8, 7])
def test_fft_fast_path_dc_nyquist_and_aliased_bins(m: int) -> None:
    # bins 0, 1, M/2 (Nyquist for even M), M - 1 (mirrored), M + 2 and 2 M + 3 (aliased)
    k = np.array([0, 1, m // 2, m - 1, m + 2, 2 * m + 3, 3])
    road = HarmonicRoad(rng(0).uniform(0.1, 1.0, k.size), k / 2.0, rng(1).uniform(0, 7, k.size),
                        period=2.0)
    t0, dt, n = -0.7, 2.0 / m, 3 * m + 1
    z, v = road.sample(t0, dt, n)
    t = t0 + dt * np.arange(n)
    # sums of 7 terms of order 1 with phases below 2 pi * 9 * 2: agreement to 1e-12 absolute
    np.testing.assert_allclose(z, road.height(t), rtol=0, atol=1e-12)
    np.testing.assert_allclose(v, road.velocity(t), rtol=0, atol=1e-10)


def test_fast_path_is_used_and_fast(monkeypatch: pytest.MonkeyPatch) -> None:
    real = ISO8608("C", 20.0, method="harmonic").realise(rng(0), 10.0)
    direct = HarmonicRoad._direct

    def forbidden(*args: object, **kwargs: object) -> np.ndarray:
        raise AssertionError("direct summation used")

    monkeypatch.setattr(HarmonicRoad, "_direct", forbidden)
    z, v = real.sample(0.0, 0.0005, 20001)
    assert z.shape == v.shape == (20001,)
    with pytest.raises(AssertionError, match="direct"):
        real.sample(0.0, 0.0004999, 20001)  # not a divisor of the period: falls back
    monkeypatch.setattr(HarmonicRoad, "_direct", direct)
    best = math.inf
    for _ in range(5):
        start = time.perf_counter()
        ISO8608("C", 20.0, method="harmonic").realise(rng(1), 10.0).sample(0.0, 0.0005, 20001)
        best = min(best, time.perf_counter() - start)
    # target < 5 ms (about 1 ms measured); 50 ms leaves room for a loaded CI machine while
    # direct summation (11 million cosines, > 100 ms) would fail
    assert best < 0.05


def test_too_short_duration_raises() -> None:
    road = ISO8608("C", 20.0, n_min=0.011, n_max=0.012, method="harmonic")
    with pytest.raises(ValueError, match="duration .* too short"):
        road.realise(rng(), 1.0)  # dn = 0.05 cycles/m: no harmonic in [0.011, 0.012]


# ----------------------------------------------------------------------------- FromSamples

def test_from_samples_interpolation_and_hold() -> None:
    road = FromSamples([0.0, 1.0, 3.0], [0.0, 0.02, -0.02], speed=2.0)
    # x = 2 t: t = 0.25 -> x = 0.5 (half of the first segment), t = 1 -> x = 2 (middle of 2nd)
    np.testing.assert_allclose(road.height([0.25, 1.0, -1.0, 5.0]), [0.01, 0.0, 0.0, -0.02],
                               rtol=0, atol=1e-16)
    # slopes 0.02 and -0.02 m/m at 2 m/s; 0 outside; at a sample point the right segment
    np.testing.assert_allclose(road.velocity([0.25, 1.0, 0.5, -1.0, 1.5, 5.0]),
                               [0.04, -0.04, -0.04, 0.0, 0.0, 0.0], rtol=0, atol=1e-16)
    assert road.heights.flags.writeable is False and road.distance.flags.writeable is False
    with pytest.raises(ValueError):
        road.distance[0] = 5.0
    same = FromSamples(np.array([0.0, 1.0, 3.0]), (0.0, 0.02, -0.02), 2.0)
    assert road == same and hash(road) == hash(same)
    assert road != FromSamples([0.0, 1.0, 3.0], [0.0, 0.02, -0.02], speed=3.0)


@pytest.mark.parametrize(("text", "delimiter"), [
    ("distance_m,height_m\n0,0\n1,0.02\n3,-0.02\n", ","),
    ("0,0\n\n1, 0.02\n# comment\n3,-0.02\n", ","),
    ("x z\n0 0\n1 0.02\n3   -0.02\n", None),
])
def test_from_csv(tmp_path, text: str, delimiter: str | None) -> None:
    path = tmp_path / "profile.csv"
    path.write_text(text)
    road = FromSamples.from_csv(path, speed=2.0, delimiter=delimiter)
    assert road == FromSamples([0.0, 1.0, 3.0], [0.0, 0.02, -0.02], 2.0)


@pytest.mark.parametrize(("text", "match"), [
    ("d,h\n0,0\n1,abc\n", "line 3 is not numeric"),
    ("0,0,1\n1,2,3\n", "expected 2 columns"),
    ("d,h\n0,0\n", "at least 2 data rows"),
    ("0,0\n0,1\n", "strictly increasing"),
    ("0,0\n1,nan\n", "height must be finite"),
])
def test_from_csv_bad_files(tmp_path, text: str, match: str) -> None:
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(ValueError, match=match):
        FromSamples.from_csv(path, speed=1.0)


def test_from_csv_missing_file(tmp_path) -> None:
    with pytest.raises(FileNotFoundError):
        FromSamples.from_csv(tmp_path / "missing.csv", speed=1.0)


# ----------------------------------------------------------------------------- interface

def test_deterministic_roads_realise_to_themselves() -> None:
    for road in (Sine(0.01, 1.0), Chirp(0.01), Bump(), Step(), FromSamples([0, 1], [0, 1], 1.0)):
        assert isinstance(road, Road) and isinstance(road, RoadRealisation)
        assert road.is_random is False
        assert road.realise(None, 5.0) is road
        with pytest.raises(ValueError, match="duration"):
            road.realise(None, 0.0)
    assert ISO8608.is_random is True


@pytest.mark.parametrize("road", [Sine(0.01, 1.0), Chirp(0.01), Bump(), Step(rise_time=0.1),
                                  FromSamples([0, 1], [0, 1], 1.0),
                                  ISO8608(method="harmonic").realise(rng(0), 5.0)],
                         ids=lambda r: type(r).__name__)
def test_shapes_and_sample(road: RoadRealisation) -> None:
    t = np.linspace(0.0, 2.0, 12).reshape(3, 4)
    for out in (road.height(t), road.velocity(t)):
        assert out.shape == (3, 4) and out.dtype == np.float64
    assert road.height(0.5).shape == ()
    z, v = road.sample(0.1, 0.01, 50)
    tt = 0.1 + 0.01 * np.arange(50)
    np.testing.assert_allclose(z, road.height(tt), rtol=0, atol=1e-15)  # rounding only
    np.testing.assert_allclose(v, road.velocity(tt), rtol=0, atol=1e-13)
    assert road.sample(0.0, 0.01, 0)[0].shape == (0,)


def test_make_road() -> None:
    assert make_road("iso-c") == ISO8608("C", speed=20.0)
    assert make_road(" ISO-H ") == ISO8608("H", speed=20.0)
    assert make_road("iso-B-36").speed == pytest.approx(10.0, rel=1e-15)
    assert make_road("iso-C-72.5").speed == pytest.approx(72.5 / 3.6, rel=1e-15)
    bump = Bump()
    assert make_road(bump) is bump


@pytest.mark.parametrize("spec", ["iso-I", "iso-", "iso-C-", "iso-C-fast", "flat", "", "iso-CC"])
def test_make_road_unknown_string(spec: str) -> None:
    with pytest.raises(ValueError, match='accepted: "iso-A"'):
        make_road(spec)


@pytest.mark.parametrize("spec", [None, 3, ISO8608])
def test_make_road_wrong_type(spec: object) -> None:
    with pytest.raises(TypeError, match="spec"):
        make_road(spec)  # type: ignore[arg-type]


@pytest.mark.parametrize(("factory", "error", "match"), [
    (lambda: Sine(-0.1, 1.0), ValueError, "amplitude"),
    (lambda: Sine(0.1, 0.0), ValueError, "frequency"),
    (lambda: Sine(0.1, math.nan), ValueError, "frequency"),
    (lambda: Sine(0.1, 1.0, phase=math.inf), ValueError, "phase"),
    (lambda: Sine(True, 1.0), TypeError, "amplitude"),
    (lambda: Sine("0.1", 1.0), TypeError, "amplitude"),
    (lambda: Chirp(0.1, f_start=0.0), ValueError, "f_start"),
    (lambda: Chirp(0.1, f_end=-1.0), ValueError, "f_end"),
    (lambda: Chirp(0.1, sweep_time=0.0), ValueError, "sweep_time"),
    (lambda: Chirp(0.1, method="cubic"), ValueError, "method"),
    (lambda: Chirp(0.1, method=1), TypeError, "method"),
    (lambda: Bump(height=0.0), ValueError, "height"),
    (lambda: Bump(height=math.nan), ValueError, "height"),
    (lambda: Bump(length=0.0), ValueError, "length"),
    (lambda: Bump(speed=-1.0), ValueError, "speed"),
    (lambda: Bump(start_distance=-1.0), ValueError, "start_distance"),
    (lambda: Bump(start_distance=None), TypeError, "start_distance"),
    (lambda: Step(height=0.0), ValueError, "height"),
    (lambda: Step(time=math.inf), ValueError, "time"),
    (lambda: Step(rise_time=-0.1), ValueError, "rise_time"),
    (lambda: ISO8608("I"), ValueError, r"road_class must be one of \['A', 'B'"),
    (lambda: ISO8608(3), TypeError, "road_class"),
    (lambda: ISO8608(speed=0.0), ValueError, "speed"),
    (lambda: ISO8608(n_min=0.0), ValueError, "n_min"),
    (lambda: ISO8608(n_min=3.0), ValueError, "n_min must be < n_max"),
    (lambda: ISO8608(n_max=math.inf), ValueError, "n_max"),
    (lambda: ISO8608(waviness=0.0), ValueError, "waviness"),
    (lambda: ISO8608().realise(np.random.default_rng(), 0.0), ValueError, "duration"),
    (lambda: ISO8608().realise(np.random.default_rng(), math.nan), ValueError, "duration"),
    (lambda: ISO8608().realise(None, 10.0), TypeError, "rng"),
    (lambda: ISO8608().realise(42, 10.0), TypeError, "rng"),
    (lambda: ISO8608().displacement_psd([0.1, 0.0]), ValueError, "n must be > 0"),
    (lambda: HarmonicRoad([1.0], [1.0, 2.0], [0.0]), ValueError, "same length"),
    (lambda: HarmonicRoad([1.0], [-1.0], [0.0]), ValueError, "frequencies"),
    (lambda: HarmonicRoad([math.nan], [1.0], [0.0]), ValueError, "amplitudes"),
    (lambda: HarmonicRoad([], [], []), ValueError, "amplitudes"),
    (lambda: HarmonicRoad([1.0], [1.5], [0.0], period=1.0), ValueError, "period"),
    (lambda: HarmonicRoad([1.0], [1.0], [0.0], period=0.0), ValueError, "period"),
    (lambda: FromSamples([0.0], [0.0], 1.0), ValueError, "distance"),
    (lambda: FromSamples([0.0, 1.0], [0.0], 1.0), ValueError, "height"),
    (lambda: FromSamples([1.0, 0.0], [0.0, 1.0], 1.0), ValueError, "distance"),
    (lambda: FromSamples([0.0, math.inf], [0.0, 1.0], 1.0), ValueError, "distance"),
    (lambda: FromSamples([0.0, 1.0], [[0.0, 1.0]], 1.0), ValueError, "height"),
    (lambda: FromSamples([0.0, 1.0], ["a", "b"], 1.0), TypeError, "height"),
    (lambda: FromSamples([0.0, 1.0], [0.0, 1.0], 0.0), ValueError, "speed"),
    (lambda: Sine(0.1, 1.0).sample(0.0, 0.0, 10), ValueError, "dt"),
    (lambda: Sine(0.1, 1.0).sample(math.nan, 0.1, 10), ValueError, "t0"),
    (lambda: Sine(0.1, 1.0).sample(0.0, 0.1, -1), ValueError, "n"),
    (lambda: Sine(0.1, 1.0).sample(0.0, 0.1, 2.0), TypeError, "n"),
    (lambda: Sine(0.1, 1.0).height("abc"), TypeError, "t"),
])
def test_bad_arguments(factory, error: type[Exception], match: str) -> None:
    with pytest.raises(error, match=match):
        factory()


def test_frozen() -> None:
    road = ISO8608("a")
    with pytest.raises(AttributeError):
        road.speed = 5.0  # type: ignore[misc]
    with pytest.raises(AttributeError):
        Bump().peak_height = 1.0  # type: ignore[misc]
    assert Sine(1, 2).amplitude == 1.0 and isinstance(Sine(1, 2).amplitude, float)


@pytest.mark.parametrize("road", [Bump(-0.02), Step(0.01, 2.0, 0.1), Chirp(0.01, method="linear"),
                                  FromSamples([0, 1], [0, 1], 1.0),
                                  ISO8608("e", method="harmonic").realise(rng(0), 5.0)],
                         ids=lambda r: type(r).__name__)
def test_pickle_round_trip(road: RoadRealisation) -> None:
    import pickle

    copy = pickle.loads(pickle.dumps(road))
    assert copy == road
    t = np.linspace(0.0, 5.0, 64)
    np.testing.assert_array_equal(copy.height(t), road.height(t))
    for value in vars(copy).values():
        if isinstance(value, np.ndarray):
            assert not value.flags.writeable  # arrays stay read-only after unpickling
