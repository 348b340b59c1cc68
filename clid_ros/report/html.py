"""``index.html`` of a report: self-contained (inline CSS, no script), relative image links.

The first visible element is the verdict in words (``Validation FAILED: …`` /
``Validation passed: …``). Every number is in a table with an ``id`` (``parameters``,
``validation``, ``comparison``, ``counters``) and carried exactly in ``data-*`` attributes as
JSON (``null`` for a missing value), so a reader can check them against ``clid identify --json``.
"""

from __future__ import annotations

import json
import math
from html import escape
from pathlib import Path
from typing import Any

from ..core.validation import verdict_rows
from . import data as d

CSS = """
body { font-family: sans-serif; max-width: 72em; margin: 1em auto; padding: 0 1em; color: #222; }
h1.pass { color: #1a7f37; } h1.fail { color: #c62828; }
table { border-collapse: collapse; margin: 0.5em 0 1em 0; }
th, td { border: 1px solid #ccc; padding: 0.2em 0.6em; text-align: right; }
th:first-child, td:first-child { text-align: left; }
tr.pass td.verdict { color: #1a7f37; font-weight: bold; }
tr.fail td.verdict { color: #c62828; font-weight: bold; }
figure { margin: 1em 0; } figure img { max-width: 100%; border: 1px solid #ddd; }
figcaption { font-size: 0.9em; color: #444; }
code { background: #f4f4f4; padding: 0 0.2em; }
"""


def _attr(value: Any) -> str:
    """A JSON value for a ``data-*`` attribute (exact: floats as their shortest repr)."""
    if isinstance(value, float) and not math.isfinite(value):
        value = None
    return escape(json.dumps(value), quote=True)


def _num(value: float | None, fmt: str = "{:.6g}") -> str:
    if value is None or not math.isfinite(value):
        return "n/a"
    return fmt.format(value)


def _poly(p: list[float]) -> str:
    return "[" + ", ".join(f"{x:.6g}" for x in p) + "]"


#: the labels of the tests on the page (the terminal tables use the ASCII ones of
#: :data:`~clid_ros.core.validation.VALIDATION_TESTS`)
LABELS = {
    "uncorrelation": "uncorrelation |RN(i)| max, i ≥ 1",
    "uncorrelation_practical": "uncorrelation, practical bound",
    "pole_closeness": "pole closeness (dominant poles)",
    "nu_gap": "Vinnicombe ν-gap",
    "fit": "closed-loop fit %",
}
RELATIONS = {"<=": "≤", ">=": "≥"}


def _parameters_table(run: d.AlgorithmRun, truth: dict[str, float]) -> str:
    res = run.result
    rows = [
        f'<table id="parameters" data-algorithm="{escape(run.algorithm)}">',
        "<tr><th>parameter</th><th>estimate</th><th>± std. dev.</th><th>true</th></tr>",
    ]
    for name, val, std in zip(res["parameter_names"], res["theta"], run.std.tolist(), strict=True):
        t = truth.get(name)
        rows.append(
            f'<tr data-name="{escape(name)}" data-value="{_attr(val)}" data-std="{_attr(std)}" '
            f'data-true="{_attr(t)}"><td>{escape(name)}</td><td>{val:.6f}</td>'
            f"<td>± {_num(std, '{:.3g}')}</td><td>{'' if t is None else f'{t:g}'}</td></tr>"
        )
    rows.append("</table>")
    return "\n".join(rows)


def validation_table(res: dict[str, Any]) -> str:
    v = res["validation"]
    rows = [
        f'<table id="validation" data-samples="{int(v["samples"])}">',
        "<tr><th>test</th><th>value</th><th>bound</th><th>verdict</th></tr>",
    ]
    for row in verdict_rows(v):
        verdict, label = row.verdict, LABELS.get(row.test, row.label)
        rows.append(
            f'<tr class="{escape(verdict)}" data-test="{row.test}" data-value="{_attr(row.value)}" '
            f'data-threshold="{_attr(row.bound)}" data-verdict="{escape(verdict)}">'
            f"<td>{escape(label)}</td><td>{_num(row.value, '{:.4g}')}</td>"
            f"<td>{RELATIONS[row.relation]} {_num(row.bound, '{:.4g}')}</td>"
            f'<td class="verdict">{"pass" if verdict == "pass" else "FAIL"}</td></tr>'
        )
    rows.append(
        f'<tr data-test="loss" data-value="{_attr(v["loss"])}" data-threshold="null" '
        f'data-verdict="null"><td>closed-loop error variance R(0)</td>'
        f"<td>{_num(v['loss'], '{:.4g}')}</td><td></td><td></td></tr>"
    )
    rows.append("</table>")
    rn = ", ".join(f"{x:.4f}" for x in v["rn"])
    rows.append(
        f'<p id="rn" data-rn="{_attr(v["rn"])}">RN(i), i = 0 … {len(v["rn"]) - 1}: [{rn}]</p>'
    )
    return "\n".join(rows)


def _comparison_table(table: d.ComparisonTable) -> str:
    cols = [*table.names, "loss", "rn_max", "nu_gap", "pole_distance", "fit_percent"]
    heads = [*table.names, "R(0)", "RN(max)", "ν-gap", "pole dist.", "fit %"]
    rows = [
        '<table id="comparison">',
        "<tr><th>method</th>"
        + "".join(f"<th>{escape(h)}</th>" for h in heads)
        + "<th>failed tests</th></tr>",
    ]
    for row in table.rows:
        stats = {
            "loss": row.loss,
            "rn_max": row.rn_max,
            "nu_gap": row.nu_gap,
            "pole_distance": row.pole_distance,
            "fit_percent": row.fit_percent,
        }
        cells = []
        for key in cols:
            val = row.theta.get(key) if key in table.names else stats[key]
            cells.append(
                f'<td data-key="{escape(key)}" data-value="{_attr(val)}">'
                f"{_num(val, '{:.4f}') if val is not None else ''}</td>"
            )
        failed = ", ".join(row.failed) if row.algorithm else ""
        if row.algorithm and not row.failed:
            failed = "none"
        alg = escape(row.algorithm or "nominal")
        rows.append(
            f'<tr data-algorithm="{alg}"><td>{escape(row.label)}</td>'
            + "".join(cells)
            + f"<td>{escape(failed)}</td></tr>"
        )
    rows.append("</table>")
    rows.append(f"<p>Uncorrelation bound 2.17/√N = {table.rn_threshold:.4f}.</p>")
    return "\n".join(rows)


def _counters_table(res: dict[str, Any], alignment: dict[str, Any] | None) -> str:
    items = list(res.get("counters", {}).items())
    items += [(f"alignment_{k}", v) for k, v in (alignment or {}).items()]
    items += [(f"late_answers_{k}", v) for k, v in (res.get("late_answers") or {}).items()]
    rows = ['<table id="counters">', "<tr><th>counter</th><th>value</th></tr>"]
    for k, v in items:
        rows.append(
            f'<tr data-key="{escape(k)}" data-value="{_attr(v)}"><td>{escape(k)}</td>'
            f"<td>{escape(str(v))}</td></tr>"
        )
    rows.append("</table>")
    return "\n".join(rows)


def write_index(
    path: Path,
    *,
    headline: str,
    passed: bool,
    summary: list[str],
    primary: d.AlgorithmRun,
    truth: dict[str, float],
    comparison: d.ComparisonTable | None,
    figures: list[tuple[str, str, str]],
    alignment: dict[str, Any] | None = None,
    sections: list[str] | None = None,
) -> None:
    """Write the report page. ``figures``: ``(file, title, caption)`` in display order;
    ``sections``: HTML put before the figures (the iteration section of a designer run)."""
    res = primary.result
    cls = "pass" if passed else "fail"
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>clid report: {escape(headline)}</title>",
        f"<style>{CSS}</style></head><body>",
        f'<h1 id="headline" class="{cls}" data-passed="{_attr(passed)}">{escape(headline)}</h1>',
    ]
    parts += [f"<p>{line}</p>" for line in summary]
    parts.append("<h2>Model</h2>")
    parts.append(_parameters_table(primary, truth))
    model = f"A = <code>{_poly(res['A'])}</code>, B = <code>{_poly(res['B'])}</code>"
    if res.get("C") is not None:
        model += f", C = <code>{_poly(res['C'])}</code>"
    parts.append(f"<p>{model} (B carries its d + 1 leading zeros).</p>")
    parts.append("<h2>Validation</h2>")
    parts.append(validation_table(res))
    if comparison is not None:
        parts.append("<h2>Comparison of algorithms on the same data</h2>")
        parts.append(_comparison_table(comparison))
    parts += sections or []
    parts.append("<h2>Figures</h2>")
    for i, (file, title, caption) in enumerate(figures, start=1):
        stem = Path(file).stem
        parts.append(
            f'<figure id="fig-{escape(stem)}"><img src="{escape(file)}" '
            f'alt="{escape(title)}"><figcaption>{i}. <b>{escape(title)}</b>. '
            f"{escape(caption)}</figcaption></figure>"
        )
    parts.append("<h2>Counters</h2>")
    parts.append(_counters_table(res, alignment))
    parts.append("</body></html>")
    path.write_text("\n".join(parts) + "\n", encoding="utf-8")
