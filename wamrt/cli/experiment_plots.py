"""The PNGs of ``wamrt experiment``: every table as a chart beside the paper's numbers, Fig. 10's learning curves
and Fig. 11's trajectories over the scene. Each function takes the experiment's JSON document (or its parts) and
writes one PNG atomically (matplotlib's Agg backend, no display)."""

from __future__ import annotations

import io
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from wamrt.files import atomic_write_bytes

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from wamrt.sample import Sample
    from wamrt.task import Task

VARIANT_COLOURS = {"paper": "tab:blue", "wamrt": "tab:orange"}
PAPER_STYLE: dict[str, Any] = {"color": "black", "ls": "--", "marker": "s", "label": "the paper"}


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save(fig: Figure, path: Path) -> None:
    """Write *fig* as a PNG at *path* (atomically) and close it."""
    plt = _pyplot()
    buf = io.BytesIO()
    fig.savefig(buf, dpi=110, bbox_inches="tight")
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())
    print(f"wrote {path}")


def _by_task(tables: list[dict[str, Any]]) -> dict[str, list[dict[str, Any]]]:
    out: dict[str, list[dict[str, Any]]] = {}
    for t in tables:
        out.setdefault(t["task"], []).append(t)
    return out


def _axes(n: int, title: str) -> tuple[Figure, list[Axes]]:
    plt = _pyplot()
    fig, axes = plt.subplots(1, n, figsize=(5.5 * n, 4), squeeze=False)
    fig.suptitle(title)
    return fig, list(axes[0])


def _paper_points(ax: Axes, paper: dict[Any, float] | None, label: str) -> None:
    if paper:
        ax.plot([int(k) for k in paper], list(paper.values()), **{**PAPER_STYLE, "label": label})


def _finish(ax: Axes, task: str, xlabel: str, ylabel: str, *, percent: bool = False) -> None:
    ax.set_title(f"{task} arm")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if percent:
        ax.set_ylim(-3, 103)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)


def table1(tables: list[dict[str, Any]], path: Path) -> None:
    """HGL reward per N trials, per task and variant; the paper's novice point and good-path level."""
    groups = _by_task(tables)
    fig, axes = _axes(len(groups), "Table 1: HGL reward after N trials of a novice user")
    for ax, (task, mine) in zip(axes, groups.items(), strict=True):
        for t in mine:
            n = [r["trials"] for r in t["rows"]]
            ax.errorbar(
                n,
                [r["hgl_reward"] for r in t["rows"]],
                yerr=[r["hgl_reward_sd"] for r in t["rows"]],
                capsize=3,
                marker="o",
                color=VARIANT_COLOURS.get(t["variant"]),
                label=f"ours, {t['variant']} (mean ± sd)",
            )
        paper = mine[0]["paper"]
        if task == "single":
            ax.plot([5], [paper["novice_after_5"]], **{**PAPER_STYLE, "ls": "none", "label": "the paper (N = 5)"})
            ax.axhline(paper["good_path"], color="black", ls=":", lw=1, label="the paper: a good path")
        _finish(ax, task, "N (user trials)", "reward of the HGL trajectory (eq. 5)")
    save(fig, path)


def table2(tables: list[dict[str, Any]], path: Path) -> None:
    """AL success % per rollouts per update (log axis), per task and variant, beside the paper's."""
    groups = _by_task(tables)
    fig, axes = _axes(len(groups), "Table 2: AL success after 100 updates")
    for ax, (task, mine) in zip(axes, groups.items(), strict=True):
        for t in mine:
            k = [r["rollouts"] for r in t["rows"]]
            ax.plot(
                k,
                [r["success"] for r in t["rows"]],
                marker="o",
                color=VARIANT_COLOURS.get(t["variant"]),
                label=f"ours, {t['variant']}",
            )
        _paper_points(ax, mine[0].get("paper"), "the paper")
        ax.set_xscale("log")
        _finish(ax, task, "rollouts per update", "success % (no bottle knocked)", percent=True)
    save(fig, path)


def table3(tables: list[dict[str, Any]], path: Path) -> None:
    """HGAL (and HGL alone) success % per N HGL rollouts, per task and variant, beside the paper's."""
    groups = _by_task(tables)
    fig, axes = _axes(len(groups), "Table 3: HGAL success per N HGL rollouts (AL 100 × 20)")
    for ax, (task, mine) in zip(axes, groups.items(), strict=True):
        for t in mine:
            n = [r["trials"] for r in t["rows"]]
            colour = VARIANT_COLOURS.get(t["variant"])
            ax.plot(n, [r["success"] for r in t["rows"]], marker="o", color=colour, label=f"HGAL, {t['variant']}")
            ax.plot(
                n,
                [r["hgl_success"] for r in t["rows"]],
                marker=".",
                ls=":",
                color=colour,
                label=f"HGL alone, {t['variant']}",
            )
        _paper_points(ax, mine[0].get("paper"), "the paper (HGAL)")
        _finish(ax, task, "N (HGL rollouts = user trials)", "success %", percent=True)
    save(fig, path)


def fig10(panels: dict[str, dict[str, Any]], path: Path, title: str) -> None:
    """Learning curves per task: AL per rollouts per update, HGAL from N HGL rollouts (the one-rollout curve in
    black), HGL after N trials as dashed levels."""
    fig, axes = _axes(len(panels), title)
    plt = _pyplot()
    cmap = plt.get_cmap("viridis")
    for ax, (task, p) in zip(axes, panels.items(), strict=True):
        for i, (k, curve) in enumerate(p["al"].items()):
            ax.plot(curve, color=cmap(0.15 + 0.6 * i / max(1, len(p["al"]) - 1)), label=f"AL, {k} rollouts")
        for n, curve in p["hgal"].items():
            black = int(n) == 1
            ax.plot(
                curve,
                color="black" if black else "tab:red",
                lw=2 if black else 1.5,
                label=f"HGAL from {n} HGL rollout{'s' if int(n) > 1 else ''}",
            )
        for j, (n, level) in enumerate(p["hgl"].items()):
            ax.axhline(level, color="0.4", ls="--", lw=1, alpha=0.5 + 0.5 * j / max(1, len(p["hgl"]) - 1))
            ax.annotate(f"HGL {n}", (len(next(iter(p["al"].values()))) - 1, level), fontsize=6, va="bottom", ha="right")
        ax.set_title(f"{task} arm")
        ax.set_xlabel("REPS update")
        ax.set_ylabel("reward of the mean trajectory (eq. 5)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6, loc="lower right")
    save(fig, path)


def scene(task: Task, samples: list[Sample], learned: dict[str, dict[str, np.ndarray]], path: Path, title: str) -> None:
    """Fig. 11: the user's samples (grey), the nominal line and each method's best trajectory over the bottles."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(task.arms), figsize=(5 * len(task.arms), 5), squeeze=False)
    fig.suptitle(title)
    for ax, a in zip(axes[0], task.arms, strict=True):
        for s in samples:
            p = s.arm(a.arm).points
            ax.plot(p[:, 1], p[:, 0], color="0.75", lw=0.7)
        line = a.line()
        ax.plot(line[:, 1], line[:, 0], "k:", label="nominal")
        for method, t in learned.items():
            p = np.asarray(t[a.arm])
            ax.plot(p[:, 1], p[:, 0], lw=2, label=method)
        for name, (bx, by) in a.bottles.items():
            ax.add_patch(plt.Circle((by, bx), task.bottle_radius, color="tab:green", alpha=0.6))
            ax.add_patch(plt.Circle((by, bx), task.clearance, fill=False, ls="--", color="tab:green"))
            ax.annotate(name, (by, bx), ha="center", va="center", fontsize=7)
        ax.set_xlabel("y [m] (robot frame)")
        ax.set_ylabel("x [m]")
        ax.set_aspect("equal")
        ax.set_title(a.arm)
        ax.invert_xaxis()
        ax.legend(fontsize=7)
    save(fig, path)
