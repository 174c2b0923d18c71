"""The ablation table of SB3 runs: each row names where its configuration differs from the
first run's and reads its a_w at the step counts asked for; mistakes are one line and exit 2."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from benchmarks.train.sb3.ablations import main

REFERENCE = {"passive-0A": 0.886, "skyhook": 0.8326}


def write_run(folder: Path, log_std: float, a_w: list[list[float]]) -> Path:
    folder.mkdir(parents=True)
    record = {"config": {"algo": "ppo", "seed": 0, "total_steps": 3000, "hyperparameters": {"log_std_init": log_std}},
              "evaluations": {"timesteps": [1000, 2000, 3000], "a_w": a_w}, "wall_time_s": 120.0,
              "steps_per_s": 25.0, "reference_a_w": REFERENCE}
    (folder / "training.json").write_text(json.dumps(record))
    return folder


def test_the_table_names_the_differing_options_and_reads_each_curve(tmp_path: Path, capsys):
    base = write_run(tmp_path / "base", -3.0, [[0.90, 0.88], [0.85, 0.83], [0.82, 0.80]])
    other = write_run(tmp_path / "other", -4.0, [[0.91, 0.89], [0.86, 0.84], [0.83, 0.83]])
    out = tmp_path / "out"
    assert main(["--run", f"base={base}", "--run", f"std -4={other}", "--checkpoints", "2000,3000",
                 "--out", str(out)]) == 0
    table = (out / "ablations.md").read_text()
    rows = {line.split(" | ")[0].strip("| "): line for line in table.splitlines() if line.startswith("| ")}
    assert "(baseline)" in rows["base"] and "| 0.8400 | 0.8100 |" in rows["base"]
    assert "hyperparameters.log_std_init: -3.0 -> -4.0" in rows["std -4"] and "| 0.8500 | 0.8300 |" in rows["std -4"]
    assert "skyhook 0.8326" in table


@pytest.mark.parametrize("argv, message", [(["--run", "no-label"], "LABEL=FOLDER"),
                                           (["--run", "x=/nonexistent/run"], "not found"),
                                           (["--run", "x=.", "--checkpoints", "2M"], "--checkpoints")])
def test_mistakes_are_one_line_and_exit_2(argv: list[str], message: str, capsys, tmp_path: Path):
    with pytest.raises(SystemExit) as exit_info:
        main([*argv, "--out", str(tmp_path / "out")])
    assert exit_info.value.code == 2
    error = capsys.readouterr().err.strip()
    assert message in error and len(error.splitlines()) == 1
