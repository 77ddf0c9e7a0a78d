"""Pictures of a rig's runs: the top view of every tool path beside the bottles (the demo's ``demo.png``), and
of one stored trajectory (``wamrt samples show --plot``)."""

from __future__ import annotations

import io
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from wamrt.files import atomic_write_bytes
from wamrt.messages import TrajectoryRecord
from wamrt.task import SINGLE, Task

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure


def top_view(
    runs: Sequence[tuple[str, TrajectoryRecord]], learned: TrajectoryRecord, path: Path, t: Task = SINGLE
) -> Path:
    """One panel per arm, in its robot frame: the nominal line, every measured tool path, the learned one."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(t.arms), figsize=(6 * len(t.arms), 4.5), squeeze=False)
    for a, ax in zip(t.arms, axes[0], strict=True):
        line = a.line()
        ax.plot(line[:, 1], line[:, 0], "k:", label="nominal (commanded)")
        for label, rec in runs:
            p = np.asarray(rec.arms[a.arm].points)
            style = {"color": "0.65", "lw": 0.9} if label.startswith("correction") else {"lw": 2}
            if label.startswith("correction"):
                label = "user corrections" if label == "correction 1" else "_nolegend_"
            ax.plot(p[:, 1], p[:, 0], label=label, **style)
        lp = np.asarray(learned.arms[a.arm].points)
        ax.plot(lp[:, 1], lp[:, 0], "--", lw=1.5, label=f"learned ({learned.method}, commanded)")
        _arm_panel(ax, t, a.arm, f"wamrt demo: {a.arm}'s tool paths measured on the emulated arm")
    return _save(fig, path)


def record_view(rec: TrajectoryRecord, path: Path, t: Task = SINGLE) -> Path:
    """One stored trajectory, per arm: its original, its points (the user-guided part in colour), I_cut and
    I_con, the bottles; reward and knocks in the title (``wamrt samples show --plot``)."""
    plt = _pyplot()
    arms = [a for a in t.arms if a.arm in rec.arms] or list(t.arms)[:1]
    fig, axes = plt.subplots(1, len(arms), figsize=(6 * len(arms), 4.5), squeeze=False)
    for a, ax in zip(arms, axes[0], strict=True):
        r = rec.arms[a.arm]
        o, p = np.asarray(r.original, dtype=float), np.asarray(r.points, dtype=float)
        if o.ndim == 2 and len(o):  # a learned or nominal trajectory has no original of its own
            ax.plot(o[:, 1], o[:, 0], "k:", label="original")
        else:
            line = a.line()
            ax.plot(line[:, 1], line[:, 0], "k:", label="nominal line")
        ax.plot(p[:, 1], p[:, 0], color="0.4", lw=1.5, label="trajectory")
        if r.cut is not None and r.connect is not None and o.ndim == 2 and len(o):
            end = len(p) - (len(o) - r.connect)
            g = p[r.cut : end + 1]
            ax.plot(g[:, 1], g[:, 0], color="tab:blue", lw=2.5, label="guided by the user")
            ax.plot(o[r.cut, 1], o[r.cut, 0], "v", color="tab:red", label=f"I_cut = {r.cut}")
            ax.plot(o[r.connect, 1], o[r.connect, 0], "^", color="tab:purple", label=f"I_con = {r.connect}")
        _arm_panel(ax, t, a.arm, f"{rec.id} ({rec.kind}, {a.arm})")
    knocked = "?" if rec.knocked is None else (", ".join(rec.knocked) or "none")
    reward = "?" if rec.reward is None else f"{rec.reward:.3f}"
    fig.suptitle(f"reward {reward}, knocked {knocked}, method {rec.method or '-'}", fontsize=9)
    return _save(fig, path)


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _arm_panel(ax: Axes, t: Task, arm: str, title: str) -> None:
    """The bottles (and their no-collision zones) of *arm*, axes in its robot frame seen from above."""
    plt = _pyplot()
    for name, (bx, by) in t.arm(arm).bottles.items():
        ax.add_patch(plt.Circle((by, bx), t.bottle_radius, color="tab:green", alpha=0.6))
        ax.add_patch(plt.Circle((by, bx), t.clearance, fill=False, ls="--", color="tab:green"))
        ax.annotate(name, (by, bx), ha="center", va="center", fontsize=7)
    ax.set_xlabel(f"y [m] ({arm}'s robot frame)")
    ax.set_ylabel("x [m]")
    ax.set_aspect("equal")
    ax.invert_xaxis()
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.32), ncol=3)
    ax.set_title(title, fontsize=9)


def _save(fig: Figure, path: Path) -> Path:
    plt = _pyplot()
    buf = io.BytesIO()
    fig.savefig(buf, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())
