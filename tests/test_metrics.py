"""Tests of mr_suspension_env.metrics against independent expectations (ISO table, closed forms)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mr_suspension_env import metrics as m

# ISO 2631-1 Table 3, |Wk| at the third-octave centres 0.5 ... 80 Hz (as listed in docs/physics.md).
ISO_WK = [0.418, 0.459, 0.477, 0.482, 0.484, 0.494, 0.531, 0.631, 0.804, 0.967, 1.039, 1.054,
          1.036, 0.988, 0.902, 0.768, 0.636, 0.513, 0.405, 0.314, 0.246, 0.186, 0.132]

# The analog Wk matches the 3-digit table within ~1.5 % (docs/physics.md; the worst case is 80 Hz);
# 2 % leaves room for that plus the table's rounding (0.0005 / 0.132 = 0.4 % at worst).
TABLE_RTOL = 0.02


def sine_with_whole_periods(f: float, dt: float, min_duration: float) -> np.ndarray:
    """Unit sine of frequency f [Hz] over the whole number of periods closest to >= min_duration."""
    periods = math.ceil(f * min_duration)
    n = round(periods / (f * dt))  # off by at most half a sample from a whole number of periods
    return np.sin(2.0 * np.pi * f * np.arange(n) * dt)


# ---------------------------------------------------------------------------- Wk definition

def test_table_constants() -> None:
    n = np.arange(-3, 20)
    assert m.WK_TABLE_FREQUENCIES.shape == (23,)
    np.testing.assert_allclose(m.WK_TABLE_FREQUENCIES, 10.0 ** (n / 10.0), rtol=1e-15)
    assert m.WK_TABLE_FREQUENCIES[0] == pytest.approx(0.501, abs=1e-3)
    assert m.WK_TABLE_FREQUENCIES[-1] == pytest.approx(79.4, abs=0.05)
    np.testing.assert_array_equal(m.WK_TABLE_MAGNITUDES, ISO_WK)


def test_wk_response_matches_iso_table() -> None:
    magnitude = np.abs(m.wk_response(m.WK_TABLE_FREQUENCIES))
    np.testing.assert_allclose(magnitude, ISO_WK, rtol=TABLE_RTOL)


def test_wk_response_peak_and_dc() -> None:
    f = np.linspace(1.0, 20.0, 19_001)  # 1 mHz grid: the peak is flat, so its value is exact
    magnitude = np.abs(m.wk_response(f))
    # Table value 1.054 is given to 3 digits; "near 6.2 Hz" is read as within the 6.3 Hz band.
    assert magnitude.max() == pytest.approx(1.054, abs=0.002)
    assert 5.6 < f[magnitude.argmax()] < 7.1
    assert m.wk_response(0.0) == 0.0  # the high-pass removes the mean
    assert m.wk_response([[1.0, 2.0]]).shape == (1, 2)


# ---------------------------------------------------------------------------- Wk weighting

@pytest.mark.parametrize("dt", [5e-3, 1e-3])  # 200 Hz (env default) and 1 kHz
def test_wk_weight_fft_sine_gain_matches_table(dt: float) -> None:
    nyquist = 0.5 / dt
    for f, expected in zip(m.WK_TABLE_FREQUENCIES, ISO_WK):
        if f >= 0.8 * nyquist:
            continue
        x = sine_with_whole_periods(f, dt, min_duration=60.0)
        gain = m.rms(m.wk_weight(x, dt)) / m.rms(x)
        # Whole periods make the circular FFT weighting exact up to a sub-sample end mismatch
        # (< 0.01 %), so only the analog-vs-table tolerance remains.
        assert gain == pytest.approx(expected, rel=TABLE_RTOL), f"f = {f:.3g} Hz"


def test_wk_weight_bilinear_1khz_within_documented_accuracy() -> None:
    dt, settle = 1e-3, 20.0  # the 0.4 Hz high-pass transient decays as exp(-t / 0.56 s)
    for f in m.WK_TABLE_FREQUENCIES:
        measured = sine_with_whole_periods(f, dt, min_duration=20.0)
        n_settle = int(settle / dt)
        x = np.sin(2.0 * np.pi * f * np.arange(n_settle + measured.size) * dt)
        y = m.wk_weight(x, dt, method="bilinear")[n_settle:]
        gain = m.rms(y) / m.rms(x[n_settle:])
        # Documented: max 1.4 % error at 1 kHz; 1.5 % adds the (< 0.01 %) measurement error.
        assert gain == pytest.approx(abs(m.wk_response(f)), rel=0.015), f"f = {f:.3g} Hz"


def test_wk_bilinear_is_causal_and_rejects_low_rates() -> None:
    impulse = np.zeros(1000)
    impulse[500] = 1.0
    y = m.wk_weight(impulse, 1e-3, method="bilinear")
    assert np.all(y[:500] == 0.0) and y[500] != 0.0
    with pytest.raises(ValueError, match="dt"):
        m.wk_bilinear_sos(5e-3)  # 200 Hz: the 100 Hz corner sits at Nyquist


def test_wk_weight_removes_mean_and_supports_batches() -> None:
    dt = 5e-3
    rng = np.random.default_rng(1)
    runs = rng.normal(size=(3, 4000)) + np.array([[0.0], [5.0], [-2.0]])
    weighted = m.wk_weight(runs, dt)
    assert weighted.shape == runs.shape
    # Wk(0) = 0 exactly in the frequency domain; 1e-12 is float round-off for 4000 samples.
    np.testing.assert_allclose(weighted.mean(axis=-1), 0.0, atol=1e-12)
    for row, out in zip(runs, weighted):
        np.testing.assert_allclose(m.wk_weight(row, dt), out, rtol=1e-12, atol=1e-12)
    a_w = m.weighted_rms(runs, dt)
    assert a_w.shape == (3,)
    np.testing.assert_allclose(a_w, np.sqrt(np.mean(weighted**2, axis=-1)), rtol=1e-12)


# ---------------------------------------------------------------------------- comfort

def test_rms_and_peak_of_sine() -> None:
    amplitude, f, dt = 2.5, 5.0, 1e-3
    x = amplitude * np.sin(2.0 * np.pi * f * np.arange(1000) * dt)  # exactly 5 periods
    # A sampled sine over whole periods has mean square exactly A^2/2 (round-off only).
    assert m.rms(x) == pytest.approx(amplitude / math.sqrt(2.0), rel=1e-12)
    assert m.peak(x) == pytest.approx(amplitude, rel=1e-12)  # the crest t = 50 ms is a sample
    assert m.max_abs(-x) == pytest.approx(amplitude, rel=1e-12)
    assert isinstance(m.rms(x), float)


def test_vdv_of_constant() -> None:
    c, dt, n = 0.7, 5e-3, 2000
    duration = n * dt
    assert m.vdv(np.full(n, c), dt) == pytest.approx(c * duration**0.25, rel=1e-12)
    assert m.vdv(np.full(n, -c), dt) == pytest.approx(c * duration**0.25, rel=1e-12)


# Lower edge of each ISO 2631-1 Annex C class [m/s^2] and the label of the class below/above it.
BOUNDARIES = [
    (0.315, "not uncomfortable", "a little uncomfortable"),
    (0.5, "a little uncomfortable", "fairly uncomfortable"),
    (0.8, "fairly uncomfortable", "uncomfortable"),
    (1.25, "uncomfortable", "very uncomfortable"),
    (2.0, "very uncomfortable", "extremely uncomfortable"),
]


@pytest.mark.parametrize(("edge", "below", "above"), BOUNDARIES)
def test_comfort_reaction_boundaries(edge: float, below: str, above: str) -> None:
    # Documented rule: a boundary value already belongs to the class above it.
    assert m.comfort_reaction(0.98 * edge) == below
    assert m.comfort_reaction(edge) == above
    assert m.comfort_reaction(1.02 * edge) == above


def test_comfort_reaction_extremes() -> None:
    assert m.comfort_reaction(0.0) == "not uncomfortable"
    assert m.comfort_reaction(50.0) == "extremely uncomfortable"


# ---------------------------------------------------------------------------- road holding

def test_dynamic_load_coefficient_of_sine() -> None:
    amplitude, static_load = 600.0, 4200.0
    force = amplitude * np.sin(2.0 * np.pi * np.arange(1000) / 100.0)  # 10 whole periods
    expected = amplitude / math.sqrt(2.0) / static_load
    assert m.dynamic_load_coefficient(force, static_load) == pytest.approx(expected, rel=1e-12)
    # A constant offset of the dynamic force does not change the DLC.
    shifted = m.dynamic_load_coefficient(force + 300.0, static_load)
    assert shifted == pytest.approx(expected, rel=1e-12)


def test_lift_off_fraction() -> None:
    static_load = 4000.0
    force = np.zeros(200)
    force[10:40] = -2.0 * static_load  # 30 samples well off the ground
    force[100:110] = -static_load  # 10 samples at exactly zero contact force: counted (<= 0)
    force[150:160] = -0.999 * static_load  # still touching: not counted
    assert m.lift_off_fraction(force, static_load) == pytest.approx(40 / 200, abs=1e-15)
    assert m.lift_off_fraction(np.zeros(50), static_load) == 0.0


# ---------------------------------------------------------------------------- working space

def test_stroke_hits() -> None:
    stroke = 0.1
    deflection = np.array([0.12, 0.11, 0.0,  # starts beyond the limit: 1
                           -0.1, -0.15, -0.1,  # reaches exactly -stroke and stays: 1
                           0.05, 0.099, 0.2, 0.0,  # 0.099 is inside, 0.2 is a hit: 1
                           0.1])  # last sample: 1
    assert m.stroke_hits(deflection, stroke) == 4
    assert m.stroke_hits(deflection[2:], stroke) == 3  # starting inside: no initial hit
    assert m.stroke_hits(np.zeros(10), stroke) == 0
    batch = np.stack([deflection, np.zeros_like(deflection)])
    np.testing.assert_array_equal(m.stroke_hits(batch, stroke), [4, 0])
    assert m.rms(np.full(5, -0.03)) == pytest.approx(0.03, rel=1e-15)


# ---------------------------------------------------------------------------- effort

def test_coil_power_and_mean_of_constant_current() -> None:
    current = np.full(300, 2.0)
    assert m.coil_power(current, 1.5) == pytest.approx(2.0**2 * 1.5, rel=1e-15)
    assert m.mean_current(current) == pytest.approx(2.0, rel=1e-15)
    # On/off at 50 % duty: mean I^2 R = (3 A)^2 / 2 x R, not (mean I)^2 R (a quarter of it).
    on_off = np.tile([0.0, 3.0], 100)
    assert m.coil_power(on_off, 2.0) == pytest.approx(9.0 / 2.0 * 2.0, rel=1e-15)
    assert m.mean_current(np.tile([-1.0, 1.0], 5)) == pytest.approx(1.0)  # documented mean |I|


def test_current_rate_of_ramp() -> None:
    dt, slope = 1e-3, 2.0
    ramp = 0.5 + slope * np.arange(1001) * dt  # 0.5 A to 2.5 A in 1 s
    assert m.current_rate(ramp, dt) == pytest.approx(slope, rel=1e-9)  # float differencing
    triangle = np.concatenate([ramp, ramp[-2::-1]])  # up then down: same |slope|
    assert m.current_rate(triangle, dt) == pytest.approx(slope, rel=1e-9)


def test_switching_rate_of_square_wave() -> None:
    f, dt, duration = 5.0, 1e-3, 2.0
    t = (np.arange(round(duration / dt)) + 0.5) * dt  # half-sample offset avoids sin(0) ties
    square = np.where(np.sin(2.0 * np.pi * f * t) > 0.0, 3.0, 0.0)
    # A square wave crosses twice per period: 2 f per second. A finite record may miss the
    # edge at its end, so the count can be short by one: tolerance 1 / duration.
    assert m.switching_rate(square, dt, 1.5) == pytest.approx(2.0 * f, abs=1.0 / duration)
    assert m.switching_rate(square, dt, 3.5) == 0.0  # threshold never reached
    assert m.switching_rate(square, dt, -1.0) == 0.0  # always above


# ---------------------------------------------------------------------------- episode

def test_episode_metrics_keys_units_and_values() -> None:
    dt, n = 5e-3, 4000
    f = m.WK_TABLE_FREQUENCIES[11]  # 10**0.8 = 6.31 Hz, |Wk| = 1.054 from the ISO table
    t = np.arange(n) * dt
    body_acc = np.sin(2.0 * np.pi * f * t)
    deflection = 0.12 * np.sin(2.0 * np.pi * 1.0 * t)  # 20 periods, 2 stroke hits each
    tire_force = 500.0 * np.sin(2.0 * np.pi * 2.0 * t)
    current = np.full(n, 2.0)
    out = m.episode_metrics(body_acc=body_acc, deflection=deflection, tire_force=tire_force,
                            current=current, dt=dt, static_load=4000.0, stroke=0.1,
                            coil_resistance=2.0, switch_threshold=1.5)
    assert set(out) == set(m.EPISODE_METRIC_UNITS)
    assert len(m.EPISODE_METRIC_UNITS) == 15
    for key, value in out.items():
        assert type(value) is (str if key == "comfort_class" else float), key
    # f T = 126.2 periods, not whole: 1 % for the wrap-around leakage plus 2 % for the table.
    assert out["body_acc_wk_rms"] == pytest.approx(1.054 / math.sqrt(2.0), rel=0.03)
    assert out["comfort_class"] == "fairly uncomfortable"  # 0.745 m/s^2
    assert out["body_acc_rms"] == pytest.approx(1.0 / math.sqrt(2.0), rel=0.01)
    assert out["vdv"] == pytest.approx(m.vdv(m.wk_weight(body_acc, dt), dt), rel=1e-12)
    assert out["body_acc_peak"] == pytest.approx(1.0, abs=1e-2)  # sampled sine peak
    assert out["dlc"] == pytest.approx(500.0 / math.sqrt(2.0) / 4000.0, rel=1e-9)
    assert out["lift_off_fraction"] == 0.0
    assert out["deflection_rms"] == pytest.approx(0.12 / math.sqrt(2.0), rel=1e-9)
    assert out["deflection_max"] == pytest.approx(0.12, rel=1e-3)
    assert out["stroke_hits"] == 40.0
    assert out["current_mean"] == pytest.approx(2.0)
    assert out["coil_power"] == pytest.approx(8.0)  # (2 A)^2 x 2 ohm
    assert out["current_rate"] == 0.0
    assert out["switching_rate"] == 0.0
    assert out["duration"] == pytest.approx(20.0)


# ---------------------------------------------------------------------------- bad input

x10 = np.ones(10)


@pytest.mark.parametrize(("call", "name"), [
    (lambda: m.rms([]), "x"),
    (lambda: m.rms(np.ones((0, 5))), "x"),
    (lambda: m.rms([1.0, np.nan]), "x"),
    (lambda: m.rms([1.0, np.inf]), "x"),
    (lambda: m.rms(np.ones((2, 2, 2))), "x"),
    (lambda: m.rms(5.0), "x"),
    (lambda: m.rms([[1.0, 2.0], [3.0]]), "x"),
    (lambda: m.wk_response([np.nan]), "f"),
    (lambda: m.wk_weight(x10, 0.0), "dt"),
    (lambda: m.wk_weight(x10, -1e-3), "dt"),
    (lambda: m.wk_weight(x10, np.nan), "dt"),
    (lambda: m.wk_weight(x10, 1e-3, method="iir"), "method"),
    (lambda: m.wk_weight([np.nan], 1e-3), "acc"),
    (lambda: m.vdv([np.inf], 1e-3), "acc_w"),
    (lambda: m.vdv(x10, 0), "dt"),
    (lambda: m.dynamic_load_coefficient(x10, 0.0), "static_load"),
    (lambda: m.dynamic_load_coefficient([], 1.0), "tire_force"),
    (lambda: m.lift_off_fraction(x10, -1.0), "static_load"),
    (lambda: m.stroke_hits(x10, 0.0), "stroke"),
    (lambda: m.stroke_hits(np.ones((1, 1, 3)), 0.1), "deflection"),
    (lambda: m.coil_power(x10, 0.0), "resistance"),
    (lambda: m.mean_current([np.nan]), "current"),
    (lambda: m.current_rate([1.0], 1e-3), "current"),
    (lambda: m.switching_rate(x10, 1e-3, np.nan), "threshold"),
    (lambda: m.switching_rate(x10, -1.0, 1.5), "dt"),
    (lambda: m.comfort_reaction(-0.1), "a_w"),
    (lambda: m.comfort_reaction(np.nan), "a_w"),
])
def test_bad_input_raises_value_error_naming_argument(call, name: str) -> None:
    with pytest.raises(ValueError, match=rf"\b{name}\b"):
        call()


@pytest.mark.parametrize(("call", "name"), [
    (lambda: m.rms([1.0 + 1.0j]), "x"),
    (lambda: m.rms(["1.0", "2.0"]), "x"),
    (lambda: m.rms([True, False]), "x"),
    (lambda: m.wk_response(None), "f"),
    (lambda: m.wk_weight(x10, [1e-3, 1e-3]), "dt"),
    (lambda: m.wk_weight(x10, "1e-3"), "dt"),
    (lambda: m.vdv(x10, True), "dt"),
    (lambda: m.stroke_hits(x10, None), "stroke"),
    (lambda: m.comfort_reaction(np.array([0.1, 0.2])), "a_w"),
    (lambda: m.comfort_reaction("0.1"), "a_w"),
])
def test_wrong_kind_of_input_raises_type_error_naming_argument(call, name: str) -> None:
    # the package convention (mr_suspension_env.validation): a bad value is a ValueError, an
    # object of the wrong kind (a sequence or a string for a number, a non-real array) a TypeError
    with pytest.raises(TypeError, match=rf"\b{name}\b"):
        call()


def test_scalars_accept_numpy_numbers() -> None:
    assert m.comfort_reaction(np.float32(0.1)) == m.comfort_reaction(np.array(0.1)) == "not uncomfortable"
    assert m.vdv(x10, np.float64(1e-3)) == m.vdv(x10, 1e-3)


def _episode(**changes):
    kwargs = dict(body_acc=x10, deflection=x10, tire_force=x10, current=x10, dt=1e-3,
                  static_load=4000.0, stroke=0.1)
    kwargs.update(changes)
    return m.episode_metrics(**kwargs)


@pytest.mark.parametrize(("changes", "name"), [
    ({"deflection": np.ones(9)}, "deflection"),
    ({"current": np.ones(11)}, "current"),
    ({"tire_force": np.ones((2, 10))}, "tire_force"),
    ({"body_acc": [1.0]}, "body_acc"),
    ({"dt": 0.0}, "dt"),
    ({"static_load": 0.0}, "static_load"),
    ({"stroke": -0.1}, "stroke"),
    ({"coil_resistance": 0.0}, "coil_resistance"),
    ({"switch_threshold": np.inf}, "switch_threshold"),
])
def test_episode_metrics_bad_input(changes: dict, name: str) -> None:
    with pytest.raises(ValueError, match=rf"\b{name}\b"):
        _episode(**changes)
