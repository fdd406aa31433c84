"""The paper's figures of a benchmark's report, as PNG: model fronts (Fig. 3), the SR baseline's
regression error (Fig. 4) and squashed real-plant fronts (Fig. 5).

Each ``plot_*`` writes its file into the benchmark directory and returns ``(caption, file name)``
(the file name None where there is nothing to plot) for :mod:`gprl.cli.report`'s table.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pandas as pd


def nn_real(nn: dict[str, Any] | None) -> dict[str, float]:
    """The NN policy's real penalty per start-state protocol, from its ``nn_policy.json``."""
    return {row["start_states"]: -float(row["real_return"]) for row in (nn or {}).get("real", [])}


def _axes(title: str, ylabel: str) -> tuple[Any, Any]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(figsize=(6.4, 4.0))
    axes.set_title(title)
    axes.set_xlabel("complexity")
    axes.set_ylabel(ylabel)
    axes.grid(alpha=0.3)
    return figure, axes


def _save(figure: Any, path: Path) -> None:
    import matplotlib.pyplot as plt

    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)


def plot_model(directory: Path, model: pd.DataFrame, nn: dict[str, Any] | None) -> tuple[str, str]:
    figure, axes = _axes("Pareto fronts on the world model (GPRL)", "model penalty")
    axes.step(model["complexity"], model["median"], where="post", label="GPRL median")
    axes.fill_between(model["complexity"], model["min"], model["max"], step="post", alpha=0.25, label="min-max")
    if nn is not None:
        axes.axhline(-nn["model_return"], linestyle="--", color="black", label="NN policy")
    axes.legend()
    _save(figure, directory / "fig_model_fronts.png")
    return "model fronts (Fig. 3)", "fig_model_fronts.png"


def plot_sr(directory: Path, baselines: Path) -> tuple[str, str | None]:
    path = baselines / "sr_regression.csv"
    if not path.is_file():
        return "SR regression error (Fig. 4)", None
    table = pd.read_csv(path)
    figure, axes = _axes("Symbolic regression of the NN policy", "regression error (RMSE)")
    for action, group in table.groupby("action"):
        axes.step(group["complexity"], group["error"], where="post", label=str(action))
    axes.legend()
    _save(figure, directory / "fig_sr_regression.png")
    return "SR regression error (Fig. 4)", "fig_sr_regression.png"


def plot_real(directory: Path, real: pd.DataFrame, nn: dict[str, Any] | None,
               zero: dict[str, float]) -> tuple[str, str]:
    import matplotlib.pyplot as plt

    protocols = list(dict.fromkeys(real["start_states"]))
    figure, axes_list = plt.subplots(1, len(protocols), figsize=(6.4 * len(protocols), 4.0), squeeze=False)
    for axes, protocol in zip(axes_list[0], protocols):
        for method, group in real[real["start_states"] == protocol].groupby("method"):
            axes.step(group["complexity"], group["median"], where="post", label=f"{method} median")
            if method == "GPRL":
                axes.fill_between(group["complexity"], group["min"], group["max"], step="post", alpha=0.25)
        if protocol in nn_real(nn):
            axes.axhline(nn_real(nn)[protocol], linestyle="--", color="black", label="NN policy")
        if protocol in zero:
            axes.axhline(zero[protocol], linestyle=":", color="grey", label="zero action")
        axes.set_title(f"squashed real-plant fronts, {protocol} start states")
        axes.set_xlabel("complexity")
        axes.set_ylabel("real penalty")
        axes.grid(alpha=0.3)
        axes.legend()
    _save(figure, directory / "fig_real_fronts.png")
    return "squashed real-plant fronts (Fig. 5)", "fig_real_fronts.png"
