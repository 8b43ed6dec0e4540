"""Learning curves: mean fitness per group with a 95 % band (matplotlib, no screen needed)."""
from __future__ import annotations

import numpy as np


def smooth(values: np.ndarray, window: int) -> np.ndarray:
    """Trailing moving average over the last axis (the first values average what exists)."""
    if window <= 1:
        return values
    c = np.cumsum(values, axis=-1, dtype=float)
    out = np.empty_like(c)
    out[..., :window] = c[..., :window] / np.arange(1, window + 1)
    out[..., window:] = (c[..., window:] - c[..., :-window]) / window
    return out


def plot_curves(labels: list[str], values: np.ndarray, out: str, title: str, ylabel: str = "fitness F per generation",
                window: int = 10, phase_starts: list[int] = ()) -> None:
    """Mean of ``values [runs, G]`` per label with a 95 % t band across its runs, smoothed
    over ``window`` generations; dashed lines where phases start. PNG/SVG/PDF by extension."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from scipy import stats

    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    g = np.arange(values.shape[1])
    for label in dict.fromkeys(labels):
        idx = [i for i, lab in enumerate(labels) if lab == label]
        v = smooth(values[idx].astype(float), window)
        mean = v.mean(axis=0)
        ax.plot(g, mean, lw=1.5, label=f"{label} (n={len(idx)})")
        if len(idx) > 1:
            half = stats.t.ppf(0.975, len(idx) - 1) * v.std(axis=0, ddof=1) / np.sqrt(len(idx))
            ax.fill_between(g, mean - half, mean + half, alpha=0.2)
    for start in phase_starts:
        ax.axvline(start, color="k", ls="--", lw=1)
    ax.set_xlabel("generation (6 s of robot time each at T = 20)")
    ax.set_ylabel(f"{ylabel}, mean of {window}" if window > 1 else ylabel)
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
