"""Figures for the ensemble, polar and sweep commands (matplotlib, imported here only, Agg)."""

from __future__ import annotations

import math

import numpy as np


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def tracks_png(path, tracks: dict, target, wind_from_rad: float, arrival_radius: float, title: str) -> None:
    """The fan of kept tracks, the start, the target circle and a wind arrow (blowing from ``wind_from``)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 7), dpi=110)
    if tracks:
        x, y = tracks["x"], tracks["y"]
        for k in range(x.shape[1]):
            ax.plot(x[:, k], y[:, k], lw=0.7, alpha=0.5, color="tab:blue")
    ax.plot(0, 0, "ko", ms=6, label="start")
    ax.add_patch(plt.Circle(target, arrival_radius, color="tab:red", fill=False, lw=1.5))
    ax.plot(*target, "r*", ms=14, label="target")
    pts = [0.0, target[0]] + ([] if not tracks else [np.nanmin(tracks["x"]), np.nanmax(tracks["x"])])
    qts = [0.0, target[1]] + ([] if not tracks else [np.nanmin(tracks["y"]), np.nanmax(tracks["y"])])
    span = max(max(pts) - min(pts), max(qts) - min(qts), 50.0)
    cx, cy = (max(pts) + min(pts)) / 2, (max(qts) + min(qts)) / 2
    ax.set_xlim(cx - 0.6 * span, cx + 0.6 * span)
    ax.set_ylim(cy - 0.6 * span, cy + 0.6 * span)
    # wind arrow in the upper-left corner, pointing where the wind blows to
    ax0, ay0 = cx - 0.45 * span, cy + 0.45 * span
    L = 0.12 * span
    dx, dy = -math.cos(wind_from_rad) * L, -math.sin(wind_from_rad) * L
    ax.annotate("", xy=(ax0 + dx / 2, ay0 + dy / 2), xytext=(ax0 - dx / 2, ay0 - dy / 2),
                arrowprops=dict(arrowstyle="->", lw=2.5, color="tab:green"))
    ax.text(ax0, ay0 - 0.08 * span, "wind", color="tab:green", ha="center")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def arrival_hist_png(path, arrival_times: np.ndarray, n_boats: int, title: str) -> None:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4), dpi=110)
    t = arrival_times[np.isfinite(arrival_times)]
    if t.size:
        ax.hist(t, bins=min(50, max(5, t.size // 10)), color="tab:blue", alpha=0.8)
        for q, style in ((0.05, ":"), (0.5, "--"), (0.95, ":")):
            ax.axvline(np.quantile(t, q), color="k", ls=style, lw=1)
    else:
        ax.text(0.5, 0.5, "no boat arrived", transform=ax.transAxes, ha="center")
    ax.set_xlabel("arrival time (s)")
    ax.set_ylabel("boats")
    ax.set_title(f"{title}: {t.size}/{n_boats} arrived (dashed median, dotted p5/p95)")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def polar_png(path, twa_rad: np.ndarray, wind_speeds: np.ndarray, speed: np.ndarray, title: str) -> None:
    """speed (S, A) m/s over twa in [0, pi]; drawn on both sides, as sailors read a polar."""
    plt = _plt()
    fig = plt.figure(figsize=(7, 7), dpi=110)
    ax = fig.add_subplot(projection="polar")
    ax.set_theta_zero_location("N")
    ax.set_theta_direction(-1)
    for s, v in enumerate(wind_speeds):
        line, = ax.plot(twa_rad, speed[s], lw=1.8, label=f"{v:g} m/s")
        ax.plot(-twa_rad, speed[s], lw=1.0, color=line.get_color(), alpha=0.5)
    ax.set_title(title)
    ax.legend(loc="lower left", bbox_to_anchor=(-0.1, -0.1), title="true wind")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def sweep_png(path, names: list, values: np.ndarray, median: np.ndarray, fraction: np.ndarray, title: str) -> None:
    """Median arrival time against the first swept parameter (one line per value of the second)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4.5), dpi=110)
    if len(names) == 1:
        ax.plot(values[:, 0], median, "o-")
    else:
        others = values[:, 1:]
        keys = sorted({tuple(r) for r in others})
        for key in keys:
            sel = np.all(others == np.array(key), axis=1)
            label = ", ".join(f"{n}={v:g}" for n, v in zip(names[1:], key))
            ax.plot(values[sel, 0], median[sel], "o-", label=label)
        ax.legend(fontsize=8)
    ax.set_xlabel(names[0])
    ax.set_ylabel("median arrival time (s)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
