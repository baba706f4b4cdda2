"""Figures like the paper's Figs. 4-5: paths in the plane and the RMS error over time."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from swarm.logfile import read_formation, read_info, read_poses, robot_ids  # noqa: E402


def plot_log(path: str | Path, out: str | Path, title: str | None = None) -> Path:
    """Write a two-panel PNG for the log at ``path``; returns the output path."""
    info = read_info(path)
    ids = robot_ids(info)
    poses = read_poses(path, ids)
    t, rms, _ = read_formation(path)
    fig, (ax_xy, ax_rms) = plt.subplots(1, 2, figsize=(12, 5), constrained_layout=True)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    finals = []
    for k, rid in enumerate(ids):
        rows = poses[rid]
        if len(rows) == 0:
            continue
        c = colors[k % len(colors)]
        ax_xy.plot(rows[:, 1], rows[:, 2], color=c, lw=1.2, label=f"robot {rid}")
        ax_xy.plot(rows[0, 1], rows[0, 2], "o", color=c, ms=5)
        _heading_marker(ax_xy, rows[-1], c)
        finals.append(rows[-1, 1:3])
    if len(finals) > 2 and len(finals) <= 12:
        ring = np.array(finals + [finals[0]])
        ax_xy.plot(ring[:, 0], ring[:, 1], "k--", lw=0.8, alpha=0.5, label="final formation")
    ax_xy.set_aspect("equal", adjustable="datalim")
    ax_xy.set_xlabel("x (m)")
    ax_xy.set_ylabel("y (m)")
    ax_xy.set_title("Paths in the plane (o start, triangle end)")
    ax_xy.grid(alpha=0.3)
    if len(ids) <= 12:
        ax_xy.legend(fontsize=8, loc="best")
    ax_rms.plot(t, rms, "k", lw=1.4)
    ax_rms.set_xlabel("t (s, simulated)")
    ax_rms.set_ylabel("RMS position error (m)")
    ax_rms.set_title("Formation RMS error")
    ax_rms.grid(alpha=0.3)
    ax_rms.set_xlim(t[0], t[-1])
    ax_rms.set_ylim(bottom=0.0)
    fig.suptitle(title or Path(path).name)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def _heading_marker(ax, row, color) -> None:
    x, y, th = row[1], row[2], row[3]
    ax.plot(x, y, marker=(3, 0, np.degrees(th) - 90), color=color, ms=10, ls="none")
