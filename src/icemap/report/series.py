"""The time series of one run as a PNG (paper Fig. 9): texture and non-ice colour along the
mission, the detections of each method, and the frames of interest."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # never a GUI: reports are built on servers and in workers

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from icemap.report.style import (DPI, NONICE_LABEL, RC_PARAMS, TEXTURE_LABEL, method_colour)

__all__ = ["time_series"]


def _time_unit(span_s: float) -> tuple[float, str]:
    if span_s > 2 * 3600:
        return 3600.0, "h"
    if span_s > 20 * 60:
        return 60.0, "min"
    return 1.0, "s"


def _label_rows(xs: np.ndarray, widths: np.ndarray) -> np.ndarray:
    """Row (0 = top) of each label at ``xs`` with ``widths`` so that labels of a row do not
    overlap (greedy, left to right; same units for both)."""
    order = np.argsort(xs, kind="stable")
    ends: list[float] = []
    rows = np.zeros(len(xs), int)
    for i in order:
        left = xs[i] - widths[i] / 2
        for r, end in enumerate(ends):
            if left > end:
                break
        else:
            r = len(ends)
            ends.append(-np.inf)
        ends[r] = xs[i] + widths[i] / 2
        rows[i] = r
    return rows


def time_series(frames: pd.DataFrame, detections: pd.DataFrame, foi: pd.DataFrame,
                path: str | Path, *, methods: list[str], max_rank_labels: int = 60) -> Path:
    """Texture and non-ice colour over the dive, frames of interest marked, detection ticks.

    Needs no navigation (the time version of Fig. 9 and the curve of Fig. 16).
    """
    path = Path(path)
    t = frames["time_s"].to_numpy(float)
    span = float(np.nanmax(t) - np.nanmin(t)) if len(t) else 0.0
    scale, unit = _time_unit(span)
    rows = max(len(methods), 1)
    with plt.rc_context(RC_PARAMS):
        fig, axes = plt.subplots(
            3, 1, sharex=True, figsize=(11, 6.2 + 0.25 * rows), dpi=DPI, layout="constrained",
            gridspec_kw={"height_ratios": [3, 3, 0.55 * rows + 0.4]})
        series = [("texture_pct", "texture (% cover)", "#1b4f72", TEXTURE_LABEL),
                  ("nonice_pct", "non-ice colour (%)", "#9c2a5b", NONICE_LABEL)]
        top = foi[foi["rank"] <= max_rank_labels] if len(foi) else foi
        for ax, (col, ylabel, colour, _) in zip(axes[:2], series):
            v = pd.to_numeric(frames[col], errors="coerce").to_numpy(float)
            ax.plot(t / scale, v, color=colour, linewidth=1.0)
            ax.fill_between(t / scale, 0, np.nan_to_num(v), color=colour, alpha=0.12,
                            linewidth=0)
            ax.set_ylabel(ylabel)
            ax.set_ylim(bottom=0)
            ax.grid(True, color="#e6e6e6")
            if len(foi):
                ft = foi["time_s"].to_numpy(float) / scale
                fv = np.interp(ft, t / scale, np.nan_to_num(v)) if len(t) else ft * 0
                ax.scatter(ft, fv, marker="v", s=22, color="black", zorder=4,
                           label="frame of interest")
        # Every frame of interest numbered by rank; labels that would touch go to a lower
        # row (the axes width in points maps time to label widths).
        lrows = np.zeros(0, int)
        if len(top) and len(t):
            lo, hi = float(np.nanmin(t)) / scale, float(np.nanmax(t)) / scale
            width_pt = axes[0].get_position().width * fig.get_figwidth() * 72
            per_pt = max(hi - lo, 1e-9) / max(width_pt, 1.0)
            labels = top["rank"].astype(int).astype(str).to_numpy()
            widths = np.array([(5.2 * len(s) + 5) * per_pt for s in labels])
            lrows = _label_rows(top["time_s"].to_numpy(float) / scale, widths)
        for row, lr in zip(top.itertuples(index=False), lrows):
            for ax in axes[:2]:
                ax.axvline(row.time_s / scale, color="#444444", linewidth=0.6, linestyle=":",
                           zorder=1)
            axes[0].annotate(str(int(row.rank)), (row.time_s / scale, 1.0),
                             xycoords=("data", "axes fraction"), xytext=(0, -3 - 11 * lr),
                             textcoords="offset points", ha="center", va="top", fontsize=8,
                             zorder=6,
                             bbox=dict(boxstyle="round,pad=0.12", fc="#fff3b0", ec="#888888",
                                       lw=0.5))
        n_rows = int(lrows.max()) + 1 if len(lrows) else 1
        for ax in axes[:2]:
            ax.set_ylim(0, ax.get_ylim()[1] * (1.12 + 0.07 * (n_rows - 1)))  # room for labels
        axes[0].set_title("Texture and non-ice colour over the dive  (\u25bc frames of interest; "
                          "numbers: their rank)")
        ax = axes[2]
        for i, m in enumerate(methods):
            # one tick per time (a frame's several detections draw the same tick; a long
            # dive has 10^6 detections, and matplotlib would draw each)
            dt = np.unique(detections.loc[detections["method"] == m, "time_s"]
                           .to_numpy(float)) / scale
            ax.eventplot([dt], lineoffsets=[rows - 1 - i], linelengths=[0.75], linewidths=1.0,
                         colors=[method_colour(m)])
        ax.set_yticks(range(rows))
        ax.set_yticklabels([m for m in reversed(methods)] if methods else [""])
        ax.set_ylim(-0.6, rows - 0.4)
        ax.set_ylabel("detections")
        ax.grid(True, axis="x", color="#e6e6e6")
        ax.set_xlabel(f"time since start of video ({unit})")
        if len(t) and np.isfinite(t).any():
            lo, hi = np.nanmin(t) / scale, np.nanmax(t) / scale
            if hi <= lo:  # one frame: a second either side of it
                lo, hi = lo - 1 / scale, hi + 1 / scale
            ax.set_xlim(lo, hi)
            f = frames["frame"].to_numpy(float)
            if len(t) >= 2 and t[-1] > t[0] and f[-1] > f[0]:
                # Linear in both directions (constant frame rate); np.interp would clamp.
                rate = (f[-1] - f[0]) / (t[-1] - t[0]) * scale
                t0, f0 = t[0] / scale, f[0]
                sec = axes[0].secondary_xaxis(
                    "top", functions=(lambda x: f0 + (np.asarray(x) - t0) * rate,
                                      lambda fr: t0 + (np.asarray(fr) - f0) / rate))
                sec.set_xlabel("frame", fontsize=8)
                sec.tick_params(labelsize=8)
        fig.savefig(path, dpi=DPI)
        plt.close(fig)
    return path
