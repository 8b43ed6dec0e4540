"""A per-group summary table of lifelong runs (early vs late fitness, regions, events)."""
from __future__ import annotations

import numpy as np


def group_rows(labels: list[str], records: dict, generations: int, last: int = 100) -> list[dict]:
    """One row per distinct label (in first-seen order), over the runs carrying it.

    ``labels[i]`` names run i's group; ``records`` are per-generation arrays ``[runs, G]``."""
    last = min(last, generations)
    first = min(50, generations)
    rows = []
    for label in dict.fromkeys(labels):
        idx = np.array([i for i, lab in enumerate(labels) if lab == label])
        f = records["fitness"][idx]
        late = f[:, -last:].mean(axis=1)
        rows.append({
            "group": label, "runs": len(idx),
            "first": float(f[:, :first].mean()), "last": float(late.mean()),
            "last_sd": float(late.std(ddof=1)) if len(idx) > 1 else 0.0,
            "regions_created": float(records["created"][idx].sum(axis=1).mean()),
            "regions_active": float(records["n_regions"][idx, -1].mean()),
            "promotions": float(records["promoted"][idx].sum(axis=1).mean()),
            "degradations": float(records["degraded"][idx].sum(axis=1).mean()),
            "exhaustions": float(records["exhausted"][idx].sum(axis=1).mean()),
            "runs_region_capacity_hit": int(records["region_evicted"][idx].any(axis=1).sum()),
            "runs_hof_full": int(records["antibody_evicted"][idx].any(axis=1).sum()),
        })
    return rows


def markdown(rows: list[dict], generations: int, last: int = 100) -> str:
    """The rows of :func:`group_rows` as a Markdown table."""
    last = min(last, generations)
    first = min(50, generations)
    lines = [f"| group | runs | first {first} F | last {last} F (sd) | regions created | active | promotions "
             f"| degradations | exhaustions | runs: region cap hit | runs: HoF full |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['group']} | {r['runs']} | {r['first']:.3f} | {r['last']:.3f} ({r['last_sd']:.3f}) | "
                     f"{r['regions_created']:.1f} | {r['regions_active']:.1f} | {r['promotions']:.1f} | "
                     f"{r['degradations']:.1f} | {r['exhaustions']:.1f} | {r['runs_region_capacity_hit']} | "
                     f"{r['runs_hof_full']} |")
    return "\n".join(lines)
