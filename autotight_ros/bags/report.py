"""The one results table of the demo and the evaluation (Markdown)."""
from __future__ import annotations

import math

COLUMNS = ("run", "node", "poses", "% certified", "RMSE pos [m]", "RMSE rot [deg]", "tp", "tn", "fn", "fp",
           "solve p50 [ms]")


def _fmt(v, spec: str) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return format(v, spec)


def row(run: str, s: dict) -> list[str]:
    return [run, s["node"], str(s["n_poses"]), _fmt(s.get("percent_certified"), ".1f"),
            _fmt(s.get("rmse_position_m"), ".3g"), _fmt(s.get("rmse_rotation_deg"), ".3g"),
            *(str(s[c]) if c in s else "-" for c in ("tp", "tn", "fn", "fp")),
            _fmt(s.get("solve_ms_p50"), ".2f")]


def markdown(rows: list[list[str]], columns: tuple = COLUMNS) -> str:
    lines = ["| " + " | ".join(columns) + " |", "|" + "|".join("---" for _ in columns) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines) + "\n"
