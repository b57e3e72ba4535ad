"""Statistics, the issue's targets and the printed tables of the benchmark."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

__all__ = ["STAGES", "summarize", "fit_exponent", "local_exponents", "Target", "TARGETS", "format_table", "fmt_ms"]

#: Stages of ``Analysis.timings_ms`` in pipeline order; ``wall`` is the benchmark's own clock
#: around the whole ``sre.analyze`` call (``total`` plus ``report``), ``cpu`` the process CPU
#: time of that call (all threads; > wall when threads overlap, < wall when the process waits).
STAGES = ("transform", "voxel", "mesh", "slope", "roughness", "plane", "ellipse", "layers", "report", "total", "wall",
          "cpu")


def summarize(values: Sequence[float]) -> dict[str, float]:
    """median, min, max, q1, q3 and n of a sample [same unit]."""
    a = np.asarray(values, dtype=np.float64)
    if a.size == 0:
        return {"n": 0}
    q1, med, q3 = np.percentile(a, [25.0, 50.0, 75.0])
    return {"n": int(a.size), "median": float(med), "min": float(a.min()), "max": float(a.max()),
            "q1": float(q1), "q3": float(q3)}


def stage_stats(runs: list[dict[str, float]]) -> dict[str, dict[str, float]]:
    """Per-stage :func:`summarize` over the timed runs of one child."""
    names = [s for s in STAGES if any(s in r for r in runs)]
    names += sorted({k for r in runs for k in r} - set(names))
    return {s: summarize([r[s] for r in runs if s in r]) for s in names}


def fit_exponent(n: Sequence[float], t: Sequence[float]) -> dict[str, float] | None:
    """Least-squares slope b of log t = a + b log n, with the R² of the fit; None for < 2 points."""
    x, y = np.log(np.asarray(n, dtype=np.float64)), np.log(np.asarray(t, dtype=np.float64))
    if x.size < 2:
        return None
    b, a = np.polyfit(x, y, 1)
    resid = y - (a + b * x)
    ss = float(((y - y.mean()) ** 2).sum())
    return {"exponent": float(b), "r2": 1.0 - float((resid ** 2).sum()) / ss if ss > 0 else 1.0,
            "n_min": float(np.exp(x.min())), "n_max": float(np.exp(x.max())), "points": int(x.size)}


def local_exponents(n: Sequence[float], t: Sequence[float]) -> list[dict[str, float]]:
    """Slope of log t between consecutive sizes (sorted by n): where the growth bends."""
    pairs = sorted(zip(n, t))
    return [{"n_from": a[0], "n_to": b[0], "exponent": math.log(b[1] / a[1]) / math.log(b[0] / a[0])}
            for a, b in zip(pairs[:-1], pairs[1:]) if b[0] > a[0] and a[1] > 0 and b[1] > 0]


@dataclass(frozen=True)
class Target:
    """One of the issue's targets: `value` must be <= `limit` (or >= for ``kind='min'``)."""

    key: str
    text: str
    limit: float
    unit: str
    kind: str = "max"

    def check(self, value: float | None) -> dict[str, Any]:
        if value is None or not math.isfinite(value):
            return {"target": self.text, "limit": self.limit, "unit": self.unit, "value": value, "pass": None,
                    "by": None}
        ok = value <= self.limit if self.kind == "max" else value >= self.limit
        # "by": how far from the limit, as a factor (> 1 means missed by that factor)
        by = value / self.limit if self.kind == "max" else (self.limit / value if value > 0 else math.inf)
        return {"target": self.text, "limit": self.limit, "unit": self.unit, "value": value, "pass": bool(ok),
                "by": by}


#: Performance round two's targets (issue 14) where it sets one, else the first round's (Kinect frame,
#: service overhead). The first round's were 100 ms and 10x at 30k, 1 s at 260k, n^1.15, 1.5 GB at 1M.
TARGETS = {
    "t30k": Target("t30k", "30k sweep, analyze + all layers, median", 50.0, "ms"),
    "peer30k": Target("peer30k", "30k sweep, peer meshing / ours", 15.0, "x", kind="min"),
    "peer16k": Target("peer16k", "16k 32-ring sweep, peer meshing / ours", 10.0, "x", kind="min"),
    "t260k": Target("t260k", "260k sweep, median", 600.0, "ms"),
    "tkinect": Target("tkinect", "Kinect frame, median", 1000.0, "ms"),
    "exponent": Target("exponent", "growth exponent 10k..1M", 1.1, ""),
    "mem1m": Target("mem1m", "peak memory at 1M points (RSS delta)", 1000.0, "MB"),
    "service": Target("service", "service overhead / compute, 30k sweep", 10.0, "%"),
}


def fmt_ms(v: float | None) -> str:
    if v is None or not math.isfinite(v):
        return "-"
    if v >= 100:
        return f"{v:.0f}"
    if v >= 10:
        return f"{v:.1f}"
    return f"{v:.2f}"


def format_table(header: Sequence[str], rows: Sequence[Sequence[str]], right: Sequence[bool] | None = None) -> str:
    """A plain-text table, columns padded; `right` aligns numeric columns right."""
    cols = len(header)
    right = list(right) if right is not None else [i > 0 for i in range(cols)]
    width = [max(len(str(header[i])), *(len(str(r[i])) for r in rows)) if rows else len(str(header[i]))
             for i in range(cols)]

    def line(cells: Sequence[str]) -> str:
        return "  ".join(str(c).rjust(width[i]) if right[i] else str(c).ljust(width[i]) for i, c in enumerate(cells))

    return "\n".join([line(header), "  ".join("-" * w for w in width), *(line(r) for r in rows)])
