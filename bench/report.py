"""Where every benchmark's figures go: the JSON report, and its Markdown table beside it."""

from __future__ import annotations

import json
from pathlib import Path


def write_report(out: str | Path, report: dict, markdown: str) -> Path:
    """Write ``report`` as JSON to ``out`` and ``markdown`` beside it (same name, ``.md``); returns that."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=1))
    table = out.with_suffix(".md")
    table.write_text(markdown.rstrip("\n") + "\n")
    return table


def pct(value: float | None) -> str:
    """A percentage for a Markdown cell: one decimal, "-" when there is none."""
    return "-" if value is None else f"{value:.1f}"


def refusal(view, exc, label: str = "name", **fields) -> dict:
    """The report entry of a view (bench.dataset.View) the pipeline refused with PipelineError ``exc``:
    object, view (its ``label`` attribute: name or index, as the report's cases name views), any other
    ``fields`` (task, class), number of points, error code and message."""
    return {"object": view.object, "view": getattr(view, label), **fields, "n_points": len(view.points),
            "error": exc.code, "message": str(exc)}
