"""How far the paper's two laws are from the offline optimal bound: a section of the paper report.

The paper's sensitivity control (mu1 0.5, mu2 25) and skyhook (1500 N s/m), each as its share
of the passive-to-limit improvement (``benchmarks.compare.gap``), on two kinds of input:

* the paper's sinusoidal inputs: a 10 mm sine at a few frequencies across the paper's band, at
  its 1 kHz control rate, one ``SINE_DURATION`` episode from rest; J = RMS z_s'' over the
  episode (the paper's figures are body-acceleration responses), the limit its optimum;
* ISO 8608 roads (``ISO_ROADS`` of the benchmark suite, its evaluation seeds, 10 s, 5 ms
  control): J = a_w and RMS z_s'', each against its own optimum, as in ``mr-compare-policies``
  (same units, so the two share the limit cache).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from controllers import registry
from mr_suspension_env.evaluation import evaluate_policy_on_suite
from mr_suspension_env.suites import ROAD_SUITE, RoadCase
from mr_suspension_env.roads import Sine

from benchmarks.compare.catalogue import BENCHMARK_OBSERVATION
from benchmarks.compare.gap import GAP_METRICS, over_roads, score_cell, shares
from benchmarks.execution.runner import Execution
from benchmarks.limit.rows import benchmark_limit
from benchmarks.reporting import markdown_table

__all__ = ["PAPER_POLICIES", "SINE_FREQUENCIES", "SINE_AMPLITUDE", "SINE_DURATION", "ISO_ROADS",
           "compute_limit_gap", "limit_gap_section"]

#: Benchmark policy name -> label in the report.
PAPER_POLICIES = {"skyhook-paper": "skyhook (1500 N s/m)", "sensitivity-paper": "sensitivity (0.5, 25)"}
REFERENCE = "passive-0A"
SINE_FREQUENCIES = (1.3, 3.0, 6.0, 11.7)   # [Hz]: body resonance, between, comfort band, wheel hop
SINE_AMPLITUDE = 0.010                     # [m], as the paper's figures here
SINE_DURATION = 4.0                        # [s]
SINE_ENV = {"sim_dt": 0.001, "control_dt": 0.001}
ISO_ROADS = ("iso-B-72", "iso-C-72", "iso-D-72")
ISO_SEEDS = 5
ISO_DURATION = 10.0


def _policies(cases: Sequence[RoadCase], indices: Sequence[int], n_seeds: int,
              env_kwargs: dict[str, Any]) -> dict[str, Any]:
    return {name: evaluate_policy_on_suite(registry.factory(name), name=name, cases=cases, n_seeds=n_seeds,
                                           env_kwargs=env_kwargs, case_indices=indices)
            for name in (REFERENCE, *PAPER_POLICIES)}


def compute_limit_gap(mode: str, cache: Path, execution: Execution = Execution()) -> dict[str, Any] | None:
    """The policies' and the limit's results on the sines and on the ISO roads (None with
    ``mode`` "off", or "auto" on a cold cache); see ``benchmark_limit`` for ``mode``; the solves
    run on ``execution``."""

    out: dict[str, Any] = {}
    sines = [RoadCase(f"sine-{f:g}Hz", Sine(SINE_AMPLITUDE, f), f"{1000 * SINE_AMPLITUDE:g} mm sine at {f:g} Hz")
             for f in SINE_FREQUENCIES]
    sine_indices = list(range(900, 900 + len(sines)))    # outside the suite; deterministic roads
    sine_env = {**SINE_ENV, "duration": SINE_DURATION, "observation": BENCHMARK_OBSERVATION}
    rows, figures, note = benchmark_limit(mode, sines, sine_indices, 1, SINE_DURATION, cache, execution,
                                          {"observation": BENCHMARK_OBSERVATION},
                                          rows={"limit-rms": "body_acc_rms"}, **SINE_ENV)
    if not rows:
        return None
    out["sine"] = {**_policies(sines, sine_indices, 1, sine_env), **rows}
    out["sine_figures"] = figures
    suite = {case.name: (i, case) for i, case in enumerate(ROAD_SUITE)}
    cases, indices = [suite[r][1] for r in ISO_ROADS], [suite[r][0] for r in ISO_ROADS]
    iso_env = {"duration": ISO_DURATION, "observation": BENCHMARK_OBSERVATION}
    rows, figures, note = benchmark_limit(mode, cases, indices, ISO_SEEDS, ISO_DURATION, cache, execution,
                                          {"observation": BENCHMARK_OBSERVATION})
    if not rows:
        return None
    out["iso"] = {**_policies(cases, indices, ISO_SEEDS, iso_env), **rows}
    out["iso_figures"] = figures
    return out


def _share(mean: float, half: float) -> str:
    if not np.isfinite(mean):
        return "n/a"
    return f"{100 * mean:.0f} %" if half <= 1e-9 else f"{100 * mean:.0f} ± {100 * half:.0f} %"


def limit_gap_section(r: dict[str, Any] | None) -> str:
    """Markdown: the section of the report (a note when the limit was not computed)."""
    lines = ["\n## Distance to the physical limit\n\n"]
    if r is None:
        lines.append("Not computed in this run (`--limit off`, or `--limit auto` with solves missing from "
                     "the cache).\n")
        return "".join(lines)
    lines.append(
        "The offline optimal bound (`mr_suspension_env.optimal`: the current sequence minimising the metric "
        "on a road known in advance, replayed through the env) against the paper's laws: each law's share of "
        "the improvement from passive 0 A to the bound, (J_passive - J_law) / (J_passive - J_limit) (0 = "
        "passive, 100 % = the bound). The bound knows the whole road ahead; the laws are feedback.\n\n"
        f"Sinusoidal inputs ({1000 * SINE_AMPLITUDE:g} mm, one {SINE_DURATION:g} s episode from rest, "
        "1 kHz control, J = RMS z_s'' over the episode):\n\n")
    sine = r["sine"]
    header = ["input", "passive 0 A [m/s^2]", "limit [m/s^2]", *(f"{label}: share" for label in PAPER_POLICIES.values())]
    rows = []
    for c, case in enumerate(sine[REFERENCE].cases):
        value = {name: float(sine[name].metrics["body_acc_rms"][c].mean()) for name in (REFERENCE, "limit-rms")}
        rows.append([case, f"{value[REFERENCE]:.3g}", f"{value['limit-rms']:.3g}",
                     *(_share(float(shares(sine, REFERENCE, name, "body_acc_rms")[c].mean()), 0.0)
                       for name in PAPER_POLICIES)])
    lines.append(markdown_table(header, rows))
    iso = r["iso"]
    lines.append(f"\nISO 8608 roads ({', '.join(ISO_ROADS)}; {ISO_SEEDS} evaluation seeds each, {ISO_DURATION:g} s, "
                 "5 ms control; mean over the roads ± 95 % CI over seeds; each metric against its own optimum):\n\n")
    header = ["policy", *(f"share on {label}" for _, label in GAP_METRICS.values()), "a_w score, IQM [95 % CI]"]
    rows = [[label, *(_share(*over_roads(shares(iso, REFERENCE, name, metric))) for metric in GAP_METRICS),
             score_cell(shares(iso, REFERENCE, name, "body_acc_wk_rms"))]
            for name, label in PAPER_POLICIES.items()]
    lines.append(markdown_table(header, rows))
    return "".join(lines)
