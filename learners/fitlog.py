"""What `rhhi evaluate` records of every fit: fits.csv, the fits' progress line, the report's parameter sections.

``fits.csv`` has one row per fit (FIT_COLUMNS): the fit's key columns, ``params`` (the learner's
parameters as JSON, every default included), ``protocol`` (the evaluation's open choices as JSON,
learners.evaluation.PROTOCOL_DEFAULTS), ``k`` (the chosen number of components; empty for a learner
without one, such as the LUT), ``k_at_cap`` (true when K is the largest the BIC search was allowed),
``bracketed`` (the BIC minimum has `k_patience` higher K after it), ``bic`` (the BIC curve as JSON,
K → BIC), ``fit_seconds``.
"""

from __future__ import annotations

import json
import math
import sys
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

FIT_COLUMNS = [
    "pair",
    "task",
    "persona",
    "method",
    "combination",
    "sampling",
    "params",
    "protocol",
    "k",
    "k_at_cap",
    "bracketed",
    "bic",
    "fit_seconds",
]


def _json(value: Any) -> str:
    return json.dumps(value, sort_keys=True, default=lambda v: v.item() if hasattr(v, "item") else str(v))


def fit_record(ds: Any, task: Any, learner: Any, fit_seconds: float) -> dict[str, Any]:
    """One row of fits.csv for a fitted learner (learners.evaluation.FitTask `task` on dataset `ds`)."""
    info = getattr(learner, "search_info", None)
    info = dict(info) if isinstance(info, dict) else {}
    curve = info.get("bic_curve") or {}
    return {
        "pair": ds.pair,
        "task": ds.task,
        "persona": ds.persona,
        "method": task.method,
        "combination": task.combination.index,
        "sampling": task.sampling.index,
        "params": _json(learner.get_params()),
        "protocol": _json(dict(task.protocol or {})),
        "k": info.get("k", ""),
        "k_at_cap": bool(info.get("k_at_cap", False)) if "k" in info else "",
        "bracketed": bool(info.get("bracketed", True)) if curve else "",
        "bic": _json({str(k): float(v) for k, v in curve.items()}) if curve else "",
        "fit_seconds": round(float(fit_seconds), 4),
    }


def write_fits(records: Mapping[str, Mapping[str, Any]], path: str | Path) -> Path:
    """fits.csv: one row per fit, in the order of the fit keys (natural sort)."""
    import pandas as pd

    from learners.params import natural_key

    rows = [dict(records[key]) for key in sorted(records, key=natural_key)]
    frame = pd.DataFrame(rows, columns=FIT_COLUMNS)
    path = Path(path)
    frame.to_csv(path, index=False)
    return path


def _duration(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "?"
    seconds = int(round(seconds))
    if seconds < 60:
        return f"{seconds} s"
    if seconds < 3600:
        return f"{seconds // 60} min {seconds % 60:02d} s"
    return f"{seconds // 3600} h {seconds % 3600 // 60:02d} min"


class FitProgress:
    """Fits done / total with an ETA on stderr: a tqdm bar on a terminal, else a line every 10 % or 30 s."""

    def __init__(self, total: int, initial: int = 0, desc: str = "fits", enabled: bool = True, stream: Any = None):
        self.total, self.done, self.initial, self.desc = int(total), int(initial), int(initial), desc
        self.enabled = enabled
        self.stream = stream or sys.stderr
        self.t0 = time.perf_counter()
        self._last_print = -math.inf
        self._last_decile = -1
        self._bar: Any = None
        if enabled and getattr(self.stream, "isatty", lambda: False)():
            from tqdm import tqdm

            self._bar = tqdm(total=total, initial=initial, desc=desc, unit="fit", file=self.stream, dynamic_ncols=True)

    def __enter__(self) -> FitProgress:
        if self.enabled and self._bar is None:
            self._line(force=True)
        return self

    def eta_s(self) -> float:
        new = self.done - self.initial
        if new <= 0:
            return math.nan
        return (time.perf_counter() - self.t0) / new * (self.total - self.done)

    def line(self) -> str:
        pct = 100.0 * self.done / self.total if self.total else 100.0
        elapsed = time.perf_counter() - self.t0
        return (
            f"{self.desc}: {self.done}/{self.total} ({pct:.0f} %), elapsed {_duration(elapsed)}, "
            f"ETA {_duration(self.eta_s()) if self.done < self.total else '0 s'}"
        )

    def _line(self, force: bool = False) -> None:
        now = time.perf_counter()
        decile = int(10 * self.done / self.total) if self.total else 10
        if force or decile > self._last_decile or now - self._last_print >= 30.0 or self.done == self.total:
            print(self.line(), file=self.stream, flush=True)
            self._last_print, self._last_decile = now, decile

    def update(self, n: int = 1) -> None:
        self.done += n
        if not self.enabled:
            return
        if self._bar is not None:
            self._bar.update(n)
        else:
            self._line()

    def __exit__(self, *exc: Any) -> None:
        if self._bar is not None:
            self._bar.close()


# ---------------------------------------------------------------------- report sections


def selection_summary(records: Mapping[str, Mapping[str, Any]]) -> Any:
    """Per persona and method with a chosen K: fits, K min / median / max, fits at the cap, not bracketed."""
    import pandas as pd

    rows = [r for r in records.values() if r.get("k", "") != ""]
    if not rows:
        return pd.DataFrame()
    frame = pd.DataFrame(rows)
    out = []
    for (persona, method), g in frame.groupby(["persona", "method"]):
        k = g["k"].astype(int)
        selected = g["bic"].astype(str) != ""
        out.append(
            {
                "persona": persona,
                "method": method,
                "fits": int(len(g)),
                "K by BIC": int(selected.sum()),
                "K min": int(k.min()),
                "K median": float(k.median()),
                "K max": int(k.max()),
                "at cap": int((g["k_at_cap"] == True).sum()),  # noqa: E712 (pandas elementwise)
                "not bracketed": int((g["bracketed"] == False).sum()),  # noqa: E712
                "fit s (median)": float(g["fit_seconds"].median()),
            }
        )
    return pd.DataFrame(out)


def append_report_sections(
    report: Path, records: Mapping[str, Mapping[str, Any]], info: Mapping[str, Any], sensitivity: Any = None
) -> None:
    """Append to report.md: every parameter of the run, the model selection per persona, the sensitivity."""
    from learners.report import markdown_table

    lines = ["", "## Parameters of every fit", ""]
    lines += ["Protocol options (learners.evaluation.PROTOCOL_DEFAULTS):", ""]
    lines += [f"- `{k}`: {json.dumps(v)}" for k, v in dict(info.get("protocol") or {}).items()]
    params_by_method: dict[str, set[str]] = {}
    for r in records.values():
        params_by_method.setdefault(str(r["method"]), set()).add(str(r["params"]))
    lines += ["", "Learner parameters as fitted (every default included; per fit in fits.csv):", ""]
    for method, values in sorted(params_by_method.items()):
        for value in sorted(values):
            lines.append(f"- {method}: `{value}`")
    sel = selection_summary(records)
    lines += ["", "## Model selection (TP-GMM K)", ""]
    if len(sel):
        lines += [markdown_table(sel, 2), ""]
        at_cap = int(sel["at cap"].sum())
        unbracketed = int(sel["not bracketed"].sum())
        if at_cap or unbracketed:
            lines += [
                f"**Warning**: {at_cap} fit(s) chose K at the search's cap and {unbracketed} did not bracket "
                "the BIC minimum (fits.csv, columns k_at_cap, bracketed): their K is set by the search's "
                "bound, not by the BIC.",
                "",
            ]
        else:
            lines += ["Every BIC minimum was bracketed inside the search (none at the cap).", ""]
    else:
        lines += ["No learner chose a number of components.", ""]
    if sensitivity is not None:
        from learners.sensitivity import sensitivity_markdown

        lines += sensitivity_markdown(sensitivity)
    with open(report, "a", encoding="utf-8") as fh:
        fh.write("\n".join(lines) + "\n")


__all__ = ["FIT_COLUMNS", "FitProgress", "append_report_sections", "fit_record", "selection_summary", "write_fits"]
