"""The trainer's final check: an agent against passive 0 A and the registry's classical laws on
held-out ISO 8608 class C roads of the benchmark suite (evaluation seeds of the seed plan).

Each policy drives the suite's same road realisations. The classical laws observe the default
signals plus ``tire_deflection`` (the clipped LQR needs it); the agent drives an env built with
the env options it was trained with (its observation, its action option), read from its folder.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from benchmarks.compare.catalogue import BENCHMARK_OBSERVATION
from benchmarks.reporting import markdown_table
from controllers import registry
from controllers.agents import AgentFolder, load_agent
from mr_suspension_env.evaluation import evaluate_policy_on_suite
from mr_suspension_env.suites import HELD_OUT_CLASS_C, ROAD_CASES, training_roads
from mr_suspension_env.vector_env import MRQuarterCarVectorEnv

__all__ = ["AGENT", "CLASSICAL_OBSERVATION", "evaluate_agent", "held_out_comparison",
           "reference_a_w", "plot_learning_curve"]

#: The agent's row in :func:`evaluate_agent`'s results.
AGENT = "agent"
#: What the registry's classical laws observe here: the benchmark's observation.
CLASSICAL_OBSERVATION: tuple[str, ...] = BENCHMARK_OBSERVATION


def evaluate_agent(agent_dir: Path, policies: Sequence[str] = ("passive-0A",), n_seeds: int = 5,
                   cases: Sequence[str] = HELD_OUT_CLASS_C) -> dict[str, dict[str, Any]]:
    """a_w (``body_acc_wk_rms``) and DLC per case and over all (means over seeds), and a_w of every
    realisation (``a_w_all``, case-major), of the agent in ``agent_dir`` (SB3 or linear, as
    ``AGENT``) and of the registry controllers ``policies`` (default gains), all on the same
    realisations. An agent that does not load or act raises (AgentFileError, ValueError: the
    whole reason); a registry law whose factory raises ValueError is reported with its error."""
    chosen = [ROAD_CASES[name] for name in cases]
    folder = AgentFolder.open(agent_dir)
    classical_env = {"observation": CLASSICAL_OBSERVATION}
    runs: dict[str, tuple[Any, Mapping[str, Any]]] = {
        AGENT: (lambda env: load_agent(env, folder), folder.evaluation_env_kwargs()),
        **{name: (registry.factory(name), classical_env) for name in policies}}
    results: dict[str, dict[str, Any]] = {}
    for name, (make, env_kwargs) in runs.items():
        try:
            result = evaluate_policy_on_suite(make, name=name, cases=chosen, n_seeds=n_seeds,
                                              env_kwargs=dict(env_kwargs))
        except ValueError as error:
            if name == AGENT:
                raise
            results[name] = {"error": str(error).split(".")[0]}
            continue
        aw, dlc = result.metrics["body_acc_wk_rms"], result.metrics["dlc"]
        results[name] = {"a_w": aw.mean(axis=1).tolist(), "dlc": dlc.mean(axis=1).tolist(),
                         "a_w_mean": float(aw.mean()), "dlc_mean": float(dlc.mean()),
                         "acc_rms_mean": float(result.metrics["body_acc_rms"].mean()),
                         "a_w_all": aw.ravel().tolist()}
    return {name: results[name] for name in (*policies, AGENT)}  # the agent (checked first) last


def held_out_comparison(agent_dir: Path, n_seeds: int = 10, classical: bool = True) -> tuple[str, dict[str, Any]]:
    """Markdown table (and the numbers) of the agent against passive 0 A and tuned skyhook and, if
    ``classical``, every classical law of the registry (``registry.CLASSICAL``, default gains)."""
    policies = ("passive-0A", *(registry.CLASSICAL if classical else ("skyhook",)))
    results = evaluate_agent(agent_dir, policies, n_seeds=n_seeds)
    header = ["policy", *(f"a_w {c}" for c in HELD_OUT_CLASS_C), "a_w mean",
              *(f"DLC {c}" for c in HELD_OUT_CLASS_C), "DLC mean"]
    rows = []
    for name, r in results.items():
        if "error" in r:
            rows.append([name, f"not run: {r['error']}", *[""] * (len(header) - 2)])
            continue
        rows.append([name, *(f"{v:.4f}" for v in r["a_w"]), f"**{r['a_w_mean']:.4f}**",
                     *(f"{v:.4f}" for v in r["dlc"]), f"**{r['dlc_mean']:.4f}**"])
    note = (f"\nMeans over {n_seeds} evaluation seeds per case (the seed plan's benchmark range, never "
            "used in training or tuning); a_w = ISO 2631-1 Wk-weighted RMS body acceleration [m/s^2], "
            "DLC = sigma(dynamic tire load) / static load. Controllers with their default gains, "
            "observing the default signals plus tire_deflection; the agent with its training env options.\n")
    return markdown_table(header, rows) + note, results


def reference_a_w(num_envs: int, seed: int, env_kwargs: Mapping[str, Any],
                  policies: Sequence[str] = ("passive-0A", "skyhook")) -> dict[str, float]:
    """Mean a_w [m/s^2] of registry ``policies`` (default gains) over one episode on the
    trainer's held-out evaluation roads (``training_roads(num_envs)`` reset with ``seed``, as
    the evaluation env is): the lines a learning curve is read against. Only the episode
    options of ``env_kwargs`` are kept (the laws act with the current and their own signals)."""
    import numpy as np

    episode = {k: v for k, v in env_kwargs.items() if k in ("duration", "sim_dt", "control_dt", "params", "damper")}
    out = {}
    for name in policies:
        env = MRQuarterCarVectorEnv(num_envs, road=training_roads(num_envs), autoreset_mode="SameStep",
                                    observation=CLASSICAL_OBSERVATION, **episode)
        law = registry.factory(name)(env)
        obs, _ = env.reset(seed=seed)
        for _ in range(env.max_steps):
            obs, _, _, _, info = env.step(law.predict(obs)[0])
        out[name] = float(np.mean(info["final_info"]["episode_metrics"]["body_acc_wk_rms"]))
    return out


def plot_learning_curve(path: Path, evaluations: Mapping[str, Any], reference: Mapping[str, float],
                        title: str) -> bool:
    """PNG of the held-out a_w against env steps, with the ``reference`` laws as lines; False
    (nothing written) without matplotlib or a_w history."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    a_w = evaluations.get("a_w") if evaluations else None
    if not a_w:
        return False
    import numpy as np

    steps = np.array(evaluations["timesteps"][-len(a_w):], dtype=float)
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(steps, [np.mean(r) for r in a_w], "o-", label="agent (held-out, deterministic)")
    for (name, value), style in zip(reference.items(), ("k--", "r:", "g-.")):
        ax.axhline(value, color=style[0], linestyle=style[1:], label=name)
    ax.set_xlabel("env steps")
    ax.set_ylabel("mean a_w [m/s^2]")
    ax.set_title(title)
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return True
