"""Where benchmark rows go: JSON under experiments/results/bench/ and a table in BENCHMARKS.md.

A row is a flat dict. `record` adds the provenance every row needs (card, date, commit) and
writes `<out>/<name>.json`; `render_markdown` rebuilds the generated part of BENCHMARKS.md
from every JSON file, so the numbers in the markdown always come from a saved measurement.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from wce_mjx.runs import RESULTS, ROOT, provenance

DEFAULT_OUT = RESULTS / "bench"
BEGIN = "<!-- BEGIN GENERATED (python -m wce_mjx.lab.bench --markdown) -->"
END = "<!-- END GENERATED -->"


def record(name: str, rows: list[dict[str, Any]], out: Path = DEFAULT_OUT) -> Path:
    """Write rows (with provenance) to `<out>/<name>.json`; return the path."""
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{name}.json"
    payload = {"name": name, **provenance(), "rows": rows}
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(payload, indent=2))
    tmp.replace(path)
    return path


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:,.4g}" if abs(v) < 1e4 else f"{v:,.0f}"
    if isinstance(v, dict):
        return ", ".join(f"{k} {_fmt(x)}" for k, x in v.items())
    return str(v)


def _table(rows: list[dict[str, Any]]) -> list[str]:
    """A markdown table of rows (scalar and dict values; list values are left out)."""
    cols = list(dict.fromkeys(k for r in rows for k, v in r.items() if not isinstance(v, list)))
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    return lines + ["| " + " | ".join(_fmt(r.get(c, "")) for c in cols) + " |" for r in rows]


def render_markdown(bench_dir: Path = DEFAULT_OUT, md: Path = ROOT / "BENCHMARKS.md") -> None:
    """Rebuild the generated section of BENCHMARKS.md from every JSON file in bench_dir."""
    parts = [BEGIN]
    for path in sorted(bench_dir.glob("*.json")):
        data = json.loads(path.read_text())
        rows = data["rows"]
        parts.append(f"\n### {data['name']}\n")
        parts.append(f"card: {data['card']} | date: {data['date']} | commit: {data['commit']} "
                     f"| jax {data['jax']} | file: `{path.relative_to(ROOT)}`\n")
        if rows:
            parts.extend(_table(rows))
        for i, r in enumerate(rows):  # list values (e.g. a profile's top kernels): the first 10
            for key, v in r.items():
                if isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
                    label = ", ".join(f"{k} {r[k]}" for k in ("phase", "seeds", "part")
                                      if k in r) or f"row {i + 1}"
                    parts.append(f"\n{key} ({label}):\n")
                    parts.extend(_table(v[:10]))
    parts.append(END)
    text = md.read_text() if md.exists() else "# Benchmarks\n\n"
    if BEGIN in text and END in text:
        head, rest = text.split(BEGIN, 1)
        tail = rest.split(END, 1)[1]
        text = head + "\n".join(parts) + tail
    else:
        text = text.rstrip() + "\n\n" + "\n".join(parts) + "\n"
    md.write_text(text)
