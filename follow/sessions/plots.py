"""Plots of a run against its reference, per axis over time (like the thesis' Figs 5.2/5.3)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from follow.errors import RecordingError
from follow.evaluate import AXES, Evaluation, Trajectory


def plot_axes(reference: Trajectory, robot: Trajectory, evaluation: Evaluation, path: str | Path,
              title: str = "") -> Path:
    """Reference (solid red) vs robot (dashed blue) per axis; writes a PNG (or any matplotlib format) to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(path)
    lo, hi = evaluation.overlap_s
    fig, axs = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    rmask = (robot.t_s >= lo - 0.5) & (robot.t_s <= hi + 0.5)
    for i, (ax, name) in enumerate(zip(axs, AXES, strict=True)):
        ax.plot(reference.t_s, reference.p_m[:, i], "-", color="red", lw=1.6, label="reference")
        ax.plot(robot.t_s[rmask], robot.p_m[rmask, i], "--", color="blue", lw=1.2, label="robot")
        score = evaluation.axis(name)
        acc = f"accuracy {score.accuracy_pct:.2f} %" if score.accuracy_pct is not None else "MAPE undefined"
        ax.set_ylabel(f"{name.upper()} (m)")
        ax.set_title(f"{name.upper()}: {acc}, RMSE {score.rmse_mm:.2f} mm", fontsize=10, loc="left")
        ax.grid(True, alpha=0.3)
        both = np.concatenate([reference.p_m[:, i], robot.p_m[rmask, i]])
        pad = max(0.005, 0.05 * float(np.ptp(both)))
        ax.set_ylim(float(np.min(both)) - pad, float(np.max(both)) + pad)
    axs[0].legend(loc="upper right")
    axs[-1].set_xlabel("time (s)")
    lag = f", lag {evaluation.lag_s * 1000:.1f} ms" if evaluation.lag_s is not None else ""
    fig.suptitle((title + " — " if title else "") + f"TCP vs reference{lag}")
    fig.tight_layout()
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(out, dpi=110)
    except (OSError, ValueError) as exc:
        raise RecordingError(f"cannot write the plot {out}: {exc}",
                             "choose a writable path ending in .png, .pdf or .svg") from None
    finally:
        plt.close(fig)
    return out
