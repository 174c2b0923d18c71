"""Reproduce Section 5 of the paper: frequency responses, robustness, eq. (27) eigenvalues.

Every frequency response is a steady-state sinusoidal simulation (``frequency_response``) at
N_FREQUENCIES log-spaced frequencies from 0.5 to 20 Hz, at a 1 kHz control rate
(sim_dt = control_dt = 1 ms), all frequencies and amplitudes of one configuration batched in one
vector env. The paper does not state its road amplitude: the figures use ROAD_AMPLITUDE = 10 mm,
and ``amplitude_study`` shows how the nonlinear responses change at 5, 10 and 20 mm. The paper
gives no damping values for Fig. 6 either: 500, 1500 and 3000 N s/m here. "Passive" in Figs. 8,
10, 13 and 14 is the MR damper at 0 A (the semi-active damper's passive mode).

Writes PNG figures, ``responses.json`` and ``report.md`` (each qualitative claim of Section 5:
reproduced or not, with the numbers) to ``--out`` (default ``runs/paper/``, untracked;
``--update-reference`` writes the committed reference ``results/paper/`` instead). The report's
last section (``benchmarks.paper.limit``) is the paper's laws' distance to the offline optimal
bound; its solves are cached with ``mr-compare-policies``' (``--limit-cache``), ``--limit off``
skips it.

    python -m benchmarks.paper [--out runs/paper | --update-reference] [--limit {on,auto,off}]
"""

from __future__ import annotations

import sys

if not __package__:  # run by path: the package is not importable
    print("run it as `python -m benchmarks.paper`", file=sys.stderr)
    raise SystemExit(2)

import argparse
import io
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from controllers import registry
from controllers.sensitivity import sensitivity_closed_loop_jacobian
from mr_suspension_env import LinearDamper, PolynomialMRDamper, QuarterCarParams
from mr_suspension_env.frequency_response import frequency_response

from benchmarks.cli import Parser, UsageError, check_output_folder, guarded
from benchmarks.execution.runner import EXECUTION_DESTS, add_execution_arguments, execution_from_args
from benchmarks.execution.store import RunLock
from benchmarks.limit.rows import add_limit_arguments
from benchmarks.paper.limit import compute_limit_gap, limit_gap_section
from benchmarks.reporting import (add_output_arguments, display_path, markdown_table, output_folder, provenance,
                        write_atomic, write_json)

N_FREQUENCIES = 32
FREQUENCIES = np.geomspace(0.5, 20.0, N_FREQUENCIES)
ROAD_AMPLITUDE = 0.010                     # [m]
AMPLITUDES = (0.005, 0.010, 0.020)         # [m]
FIG6_DAMPING = (500.0, 1500.0, 3000.0)     # [N s/m]
FIG9_MU2 = (0.0, 5.0, 25.0, 100.0)
HEAVY = QuarterCarParams(sprung_mass=450.0)
SOFT = QuarterCarParams(spring_stiffness=22_000.0)
NOMINAL = QuarterCarParams()
ENV = {"sim_dt": 0.001, "control_dt": 0.001}
BODY_BAND = (0.8, 2.0)       # [Hz] around the body resonance (about 1.2-1.3 Hz)
WHEEL_BAND = (9.0, 14.0)     # [Hz] around the wheel hop (the paper quotes 11.7 Hz)
WHEEL_HOP = 11.7             # [Hz], the paper's unsprung-mass resonance
LOW_BAND = (0.5, 3.0)
HIGH_BAND = (3.0, 20.0)
COMFORT_BAND = (4.0, 8.0)    # ISO 2631: most sensitive range of vertical vibration


def _policies() -> dict[str, Callable[..., Callable[[Any], Any]]]:
    """The paper's three laws with the paper's gains (from ``controllers.registry``), as
    ``gains -> make_policy(env)``; the sensitivity law's ``nominal`` is its ``nominal_params``."""
    return {
        "passive": registry.get("passive-0A").factory,
        "skyhook": registry.get("skyhook-paper").factory,
        "sensitivity": lambda nominal=None, **gains: registry.factory("sensitivity-paper",
                                                                      nominal_params=nominal, **gains),
    }


def response(policy: Callable[[Any], Any], *, params: QuarterCarParams = NOMINAL,
             damper=None, amplitudes: Sequence[float] = (ROAD_AMPLITUDE,)) -> dict[str, np.ndarray]:
    """Gains (n_amp, n_freq): body_acc [1/s^2], body_pos (= body_acc / w^2 for the first
    harmonic, exact) and deflection [-]."""
    kwargs = dict(ENV, params=params, damper=damper if damper is not None else PolynomialMRDamper())
    gains = frequency_response(policy, FREQUENCIES, amplitudes, env_kwargs=kwargs, settle=8.0, measure=4.0)
    gains["body_pos"] = gains["body_acc"] / (2 * np.pi * FREQUENCIES) ** 2
    return gains


def band(gain: np.ndarray, lo_hi: tuple[float, float], how: str = "max") -> float:
    mask = (FREQUENCIES >= lo_hi[0]) & (FREQUENCIES <= lo_hi[1])
    values = np.asarray(gain)[..., mask]
    return float(values.max() if how == "max" else np.sqrt(np.mean(values ** 2)))


def at(gain: np.ndarray, frequency: float) -> float:
    """The gain at ``frequency`` [Hz], interpolated in log-log."""
    return float(np.exp(np.interp(np.log(frequency), np.log(FREQUENCIES), np.log(gain))))


def compute() -> dict[str, Any]:
    p = _policies()
    out: dict[str, Any] = {}
    out["fig6"] = {c: response(p["passive"](), damper=LinearDamper(c))["body_acc"][0] for c in FIG6_DAMPING}
    passive0 = response(p["passive"]())
    out["passive0"] = passive0["body_acc"][0]
    out["fig9"] = {mu2: response(p["sensitivity"](mu2=mu2))["body_acc"][0] for mu2 in FIG9_MU2}
    out["fig8"] = {"passive 0 A": out["passive0"], "sensitivity mu2 = 0": out["fig9"][0.0]}
    out["skyhook"] = response(p["skyhook"]())["body_acc"][0]
    out["fig10"] = {"passive 0 A": out["passive0"], "skyhook c_sky = 1500": out["skyhook"],
                    "sensitivity mu1 = 0.5, mu2 = 25": out["fig9"][25.0]}
    robust: dict[str, dict[str, np.ndarray]] = {}
    for label, plant in (("m_s = 450 kg", HEAVY), ("k_s = 22000 N/m", SOFT)):
        robust[label] = {
            "transmissibility nominal plant": response(p["sensitivity"](mu2=0.0))["body_pos"][0],
            "transmissibility changed plant": response(p["sensitivity"](mu2=0.0, nominal=NOMINAL),
                                                       params=plant)["body_pos"][0],
            "passive 0 A": response(p["passive"](), params=plant)["body_acc"][0],
            "skyhook": response(p["skyhook"](), params=plant)["body_acc"][0],
            "sensitivity (nominal model)": response(p["sensitivity"](nominal=NOMINAL), params=plant)["body_acc"][0],
        }
    out["robust"] = robust
    out["amplitudes"] = {
        "passive 0 A": response(p["passive"](), amplitudes=AMPLITUDES)["body_acc"],
        "skyhook": response(p["skyhook"](), amplitudes=AMPLITUDES)["body_acc"],
        "sensitivity": response(p["sensitivity"](), amplitudes=AMPLITUDES)["body_acc"],
    }
    out["eigen"] = eigenvalues()
    return out


def eigenvalues(currents: Sequence[float] = tuple(np.linspace(0.0, 3.0, 13))) -> list[dict[str, Any]]:
    rows = []
    for current in currents:
        lin = sensitivity_closed_loop_jacobian(NOMINAL, PolynomialMRDamper(), float(current))
        rows.append({"current": float(current), "eigenvalues": lin.eigenvalues,
                     "zeros": lin.zero_eigenvalue_count(), "claim": lin.is_paper_claim_true(),
                     "max_real_nonzero": float(np.max(lin.eigenvalues.real[np.abs(lin.eigenvalues) > 1e-6]))})
    return rows


def claims(r: dict[str, Any]) -> list[tuple[str, str, str]]:
    """(claim, verdict, numbers) for each qualitative claim of Section 5."""
    rows = []
    f6 = r["fig6"]
    peaks = [band(f6[c], BODY_BAND) for c in FIG6_DAMPING]
    wheel = [band(f6[c], WHEEL_BAND) for c in FIG6_DAMPING]
    between = [band(f6[c], COMFORT_BAND, "rms") for c in FIG6_DAMPING]
    high = [band(f6[c], (15.0, 20.0), "rms") for c in FIG6_DAMPING]
    ok = peaks[0] > peaks[1] > peaks[2] and wheel[0] > wheel[1] > wheel[2] and between[0] < between[2] and high[0] < high[2]
    rows.append(("Fig. 6: more passive damping lowers the resonance peaks but loses isolation "
                 "between and above them", "reproduced" if ok else "not reproduced",
                 f"c = {FIG6_DAMPING} N s/m: body peak {_f(peaks)}, wheel peak {_f(wheel)} 1/s^2; "
                 f"RMS gain 4-8 Hz {_f(between)}, 15-20 Hz {_f(high)}"))
    p0, s0 = r["passive0"], r["fig9"][0.0]
    low_p, low_s = band(p0, LOW_BAND, "rms"), band(s0, LOW_BAND, "rms")
    rows.append(("Fig. 8: sensitivity control with mu2 = 0 is poor at low frequency versus passive",
                 "reproduced" if low_s > low_p else "not reproduced",
                 f"RMS gain 0.5-3 Hz: passive 0 A {low_p:.3g}, sensitivity mu2 = 0 {low_s:.3g} 1/s^2; "
                 f"body peak {band(p0, BODY_BAND):.3g} vs {band(s0, BODY_BAND):.3g}"))
    low = [band(r["fig9"][m], LOW_BAND, "rms") for m in FIG9_MU2]
    hi = [band(r["fig9"][m], HIGH_BAND, "rms") for m in FIG9_MU2]
    rows.append(("Fig. 9: larger mu2 improves the low-frequency range (below 3 Hz)",
                 _trend(low), f"mu2 = {FIG9_MU2}: RMS gain 0.5-3 Hz {_f(low)} 1/s^2"))
    rows.append(("Fig. 9: larger mu2 also improves the high-frequency range (above 3 Hz)",
                 _trend(hi), f"mu2 = {FIG9_MU2}: RMS gain 3-20 Hz {_f(hi)} 1/s^2"))
    sky, sens = r["skyhook"], r["fig9"][25.0]
    body = [band(x, BODY_BAND) for x in (p0, sky, sens)]
    wheel = [at(x, WHEEL_HOP) for x in (p0, sky, sens)]
    wheel_band = [band(x, (11.0, 14.0), "rms") for x in (p0, sky, sens)]
    similar = abs(body[1] - body[2]) <= 0.15 * max(body[1], body[2])
    rows.append(("Fig. 10: skyhook (1500) and sensitivity (0.5, 25) are similar at the body resonance",
                 "reproduced" if similar else "not reproduced",
                 f"body peak passive/skyhook/sensitivity {_f(body)} 1/s^2 (similar = within 15 %)"))
    better = wheel[2] < 0.97 * wheel[1]
    rows.append(("Fig. 10: sensitivity is better than skyhook at the 11.7 Hz wheel-hop resonance",
                 "reproduced" if better else "not reproduced",
                 f"gain at 11.7 Hz passive/skyhook/sensitivity {_f(wheel)} 1/s^2, RMS 11-14 Hz "
                 f"{_f(wheel_band)} (better = at least 3 % lower; every damper shares the gain "
                 f"k_t/m_s = 436 1/s^2 at the invariant point, 10.25 Hz, close by)"))
    full = (0.5, 20.0)
    sens_nom = band(r["fig9"][25.0], full, "rms") / band(p0, full, "rms")
    for label, rr in r["robust"].items():
        t_nom = band(rr["transmissibility nominal plant"], BODY_BAND)
        t_new = band(rr["transmissibility changed plant"], BODY_BAND)
        sens_new = band(rr["sensitivity (nominal model)"], full, "rms") / band(rr["passive 0 A"], full, "rms")
        sky_new = band(rr["skyhook"], full, "rms") / band(rr["passive 0 A"], full, "rms")
        mild = abs(sens_new - sens_nom) <= 0.1 * sens_nom
        rows.append((f"Figs. 11-14 ({label}, the controller keeps the nominal 390 kg / 25 kN/m model): "
                     "the sensitivity law stays effective (its gain relative to passive changes little)",
                     "reproduced" if mild else "not reproduced",
                     f"RMS acc gain 0.5-20 Hz relative to passive 0 A on the same plant: nominal plant "
                     f"{sens_nom:.3f}, changed plant {sens_new:.3f} (skyhook there {sky_new:.3f}); body-resonance "
                     f"transmissibility z_s/z_r with mu2 = 0: nominal {t_nom:.3g}, changed {t_new:.3g}"))
    eig = r["eigen"]
    holds = all(row["claim"] for row in eig)
    rows.append(("Eq. (27): over 0-3 A all eigenvalues have negative real parts but one zero",
                 "reproduced" if holds else "not reproduced",
                 f"zero eigenvalues per current {[row['zeros'] for row in eig]}; largest nonzero real part "
                 f"{max(row['max_real_nonzero'] for row in eig):.3g} 1/s"))
    return rows


def _trend(gains: Sequence[float], tolerance: float = 0.03) -> str:
    """Verdict on "a larger gain lowers this response": changes within ``tolerance`` of the
    first value are no effect."""
    change = (gains[-1] - gains[0]) / gains[0]
    if abs(change) <= tolerance:
        return f"not reproduced: no significant effect ({100 * change:+.1f} % over the range)"
    if change < 0:
        return f"reproduced ({100 * change:+.1f} % over the range)"
    return f"not reproduced: the response grows ({100 * change:+.1f} % over the range)"


def _f(values: Sequence[float]) -> str:
    return "(" + ", ".join(f"{v:.3g}" for v in values) + ")"


def figures(r: dict[str, Any], out: Path) -> list[str]:
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return []
    written = []

    def save(fig, name: str) -> None:
        buffer = io.BytesIO()
        fig.savefig(buffer, format="png", dpi=110, metadata={"Software": None})
        plt.close(fig)
        write_atomic(out / name, buffer.getvalue())
        written.append(name)

    def plot(curves: dict[str, np.ndarray], title: str, name: str, ylabel: str = "|z_s'' / z_r| [1/s^2]") -> None:
        fig, ax = plt.subplots(figsize=(7, 4.5))
        for label, gain in curves.items():
            ax.loglog(FREQUENCIES, gain, marker=".", label=str(label))
        ax.set_xlabel("frequency [Hz]")
        ax.set_ylabel(ylabel)
        ax.set_title(title, fontsize=10)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        save(fig, name)

    amp = f"road amplitude {1000 * ROAD_AMPLITUDE:.0f} mm"
    plot({f"c = {c:.0f} N s/m": g for c, g in r["fig6"].items()}, f"Fig. 6: passive linear dampers ({amp})", "fig06_passive.png")
    plot(r["fig8"], f"Fig. 8: sensitivity mu1 = 0.5, mu2 = 0 vs passive ({amp})", "fig08_sensitivity_mu2_0.png")
    plot({f"mu2 = {m:g}": g for m, g in r["fig9"].items()}, f"Fig. 9: sensitivity, mu1 = 0.5 ({amp})", "fig09_mu2.png")
    plot(r["fig10"], f"Fig. 10: passive, skyhook, sensitivity ({amp})", "fig10_comparison.png")
    for k, (label, rr) in enumerate(r["robust"].items()):
        plot({key: rr[key] for key in ("transmissibility nominal plant", "transmissibility changed plant")},
             f"Fig. {11 + k}: transmissibility, sensitivity mu2 = 0, plant {label}", f"fig{11 + k}_transmissibility.png",
             ylabel="|z_s / z_r| [-]")
        plot({key: rr[key] for key in ("passive 0 A", "skyhook", "sensitivity (nominal model)")},
             f"Fig. {13 + k}: plant {label}, controllers keep the nominal model", f"fig{13 + k}_robustness.png")
    fig, axes = plt.subplots(1, 3, figsize=(13, 4), sharey=True)
    for ax, (label, gains) in zip(axes, r["amplitudes"].items()):
        for a, g in zip(AMPLITUDES, gains):
            ax.loglog(FREQUENCIES, g, marker=".", label=f"{1000 * a:.0f} mm")
        ax.set_title(label)
        ax.set_xlabel("frequency [Hz]")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    axes[0].set_ylabel("|z_s'' / z_r| [1/s^2]")
    fig.tight_layout()
    save(fig, "amplitude_dependence.png")
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for row in r["eigen"]:
        ev = row["eigenvalues"]
        ax.scatter(ev.real, ev.imag, s=12, color=plt.cm.viridis(row["current"] / 3.0))
    ax.axvline(0.0, color="k", lw=0.8)
    ax.set_xscale("symlog", linthresh=1.0)
    ax.set_xlabel("real part [1/s]")
    ax.set_ylabel("imaginary part [rad/s]")
    ax.set_title("Eq. (27): closed-loop eigenvalues, I = 0 ... 3 A (colour)")
    fig.tight_layout()
    save(fig, "eigenvalues.png")
    return written


def report(r: dict[str, Any], rows: list[tuple[str, str, str]], written: list[str], seconds: float,
           limit_section: str = "") -> str:
    lines = ["# The paper's Section 5, reproduced\n",
             f"Steady-state sinusoidal responses at {N_FREQUENCIES} frequencies from 0.5 to 20 Hz, "
             f"control and physics at 1 kHz, road amplitude {1000 * ROAD_AMPLITUDE:.0f} mm (the paper does "
             "not give one; `amplitude_dependence.png` shows 5, 10 and 20 mm). Passive = MR damper at 0 A "
             f"except in Fig. 6 (linear dampers {FIG6_DAMPING} N s/m). Gains are first-harmonic "
             "amplitude ratios. Generated by `python -m benchmarks.paper`.\n",
             "\n## Claims\n\n", markdown_table(["claim (Section 5)", "verdict", "numbers"], rows),
             "\n## Amplitude dependence (nonlinear responses)\n\n"]
    amp_rows = []
    for label, gains in r["amplitudes"].items():
        amp_rows.append([label, *(f"{band(g, BODY_BAND):.3g} / {band(g, WHEEL_BAND):.3g}" for g in gains)])
    lines.append(markdown_table(["policy", *(f"{1000 * a:.0f} mm: body / wheel peak" for a in AMPLITUDES)], amp_rows))
    lines.append("\n## Eigenvalues of eq. (27)\n\n")
    lines.append(markdown_table(["I [A]", "zero eigenvalues", "largest nonzero real part [1/s]", "claim holds"],
                                [[f"{row['current']:.2f}", row["zeros"], f"{row['max_real_nonzero']:.4g}", row["claim"]]
                                 for row in r["eigen"]]))
    lines.append(limit_section)
    lines.append("\n## Figures\n\n" + "".join(f"- `{name}`\n" for name in written))
    return "".join(lines)


def main(argv: Sequence[str] | None = None) -> None:
    """The paper figures' command (see the module docstring)."""
    guarded("python -m benchmarks.paper", lambda: _main(argv))


def _main(argv: Sequence[str] | None) -> None:
    parser = Parser(prog="python -m benchmarks.paper", description=__doc__,
                    formatter_class=argparse.RawDescriptionHelpFormatter)
    add_output_arguments(parser, "paper")
    add_limit_arguments(parser, default="on")
    add_execution_arguments(parser)
    args = parser.parse_args(argv)
    out = output_folder(parser, args, "paper", ignore=("limit_cache", *EXECUTION_DESTS))
    try:
        check_output_folder(out)
    except UsageError as error:
        parser.error(str(error))
    execution = execution_from_args(parser, args)
    with RunLock(out, "paper run"):
        _run(args, out, execution)


def _run(args: argparse.Namespace, out: Path, execution: Any) -> None:
    start = time.perf_counter()
    r = compute()
    rows = claims(r)
    gap = compute_limit_gap(args.limit, args.limit_cache, execution)
    written = figures(r, out)
    seconds = time.perf_counter() - start
    text = report(r, rows, written, seconds, limit_gap_section(gap))
    write_atomic(out / "report.md", text)
    write_json(out / "responses.json", {
        "config": provenance({"out": display_path(out)}), "frequencies": FREQUENCIES.tolist(),
        "fig6": {str(k): v.tolist() for k, v in r["fig6"].items()},
        "fig9": {str(k): v.tolist() for k, v in r["fig9"].items()},
        "skyhook": r["skyhook"].tolist(), "passive0": r["passive0"].tolist(),
        "claims": [dict(zip(("claim", "verdict", "numbers"), row)) for row in rows]})
    print(text)
    print(f"{seconds:.0f} s")


if __name__ == "__main__":
    main()
