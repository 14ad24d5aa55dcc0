"""``python -m occbench.report [scale=smoke] [results_dir=results] [out=reports] [tables=all]``.

Turns the runs under ``results/<scale>/`` into one table per ablation file, beside the paper's
numbers: ``reports/<table>.{md,tex,csv,png}`` and ``reports/index.md``. Per row: mean ± std over seeds
and their count, the paper's value, the delta against the table's reference row beside the paper's
delta, and whether the two deltas have the same sign. Rows without results are shown as missing.
``tables=a,b`` rewrites only those tables' files; ``index.md`` always lists every table.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pandas as pd

from occbench.ablation import ABLATIONS_DIR, Row, Table, load_tables
from occbench.errors import OccbenchError
from occbench.utils import atomic_write_text, read_json

MISSING = "—"


@dataclass
class RowResult:
    """Our numbers for one row (percent), one list entry per seed."""

    values: dict[str, list[float]]
    data: str | None = None
    scale: str | None = None

    def mean(self, metric: str) -> float | None:
        vals = self.values.get(metric, [])
        return float(np.mean(vals)) if vals else None

    def std(self, metric: str) -> float | None:
        vals = self.values.get(metric, [])
        return float(np.std(vals, ddof=1)) if len(vals) > 1 else None

    @property
    def seeds(self) -> int:
        return max((len(v) for v in self.values.values()), default=0)


def lookup(metrics: dict, key: str) -> float | None:
    """A value of ``metrics.json`` by name: ``test/iou`` is looked up in ``test``, then ``final``."""
    for section in ("test", "final"):
        value = metrics.get(section, {}).get(key)
        if value is not None and math.isfinite(value):
            return float(value)
    return None


def collect(table: Table, results: Path, scale: str) -> dict[str, RowResult]:
    """Per row, the newest finished run of each seed under ``results/<scale>/<table>/<row>/``."""
    out = {}
    for row in table.runnable:
        newest: dict[str, Path] = {}
        for path in (results / scale / table.name / row.name).glob("seed*-*/metrics.json"):
            seed = path.parent.name.split("-")[0]
            if seed not in newest or path.stat().st_mtime > newest[seed].stat().st_mtime:
                newest[seed] = path
        result = RowResult(values={m: [] for m in table.metrics})
        for path in newest.values():
            metrics = read_json(path)
            result.data, result.scale = metrics.get("data"), metrics.get("scale")
            for name, key in table.metrics.items():
                value = lookup(metrics, key)
                if value is not None:
                    result.values[name].append(100 * value)
        out[row.name] = result
    return out


def bench_rows(table: Table, bench_file: Path) -> tuple[Table, dict[str, RowResult]]:
    """A ``kind: bench`` table with our measured rows (from ``python -m occbench.bench``) appended."""
    if not bench_file.is_file():
        return table, {}
    rows, results = [], {}
    for entry in read_json(bench_file).get("efficiency", []):
        name = f"ours_{entry['name']}_{entry['scale']}"
        rows.append(Row(name=name, label=f"ours: {entry['label']}, scale={entry['scale']} ({entry['memory_kind']})"))
        results[name] = RowResult(values={m: [float(entry[m])] for m in table.metrics if entry.get(m) is not None},
                                  data="random batches", scale=entry["scale"])
    return replace(table, rows=table.rows + tuple(rows)), results


def _fmt(value: float | None, std: float | None = None, signed: bool = False) -> str:
    if value is None:
        return MISSING
    text = f"{value:+.2f}" if signed else f"{value:.2f}"
    return f"{text} ± {std:.2f}" if std is not None else text


def _sign_agrees(ours: float | None, paper: float | None) -> str:
    if ours is None or paper is None:
        return ""
    return "yes" if np.sign(round(ours, 2)) == np.sign(round(paper, 2)) else "no"


def headline_metrics(table: Table) -> list[str]:
    """Metrics shown with deltas and sign agreement (IoU and mIoU); the rest (per-class IoU) get one cell."""
    metrics = list(table.metrics)
    return metrics if table.kind != "train" else metrics[:2]


def build_frame(table: Table, results: dict[str, RowResult]) -> pd.DataFrame:
    """One row per table row. Headline metrics: ours (mean ± std), paper, Δ ours, Δ paper and whether the
    deltas agree in sign; other metrics: one ``ours / paper`` cell each."""
    ref = table.row(table.reference_row) if table.reference_row else None
    headline = headline_metrics(table)
    records = []
    for row in table.rows:
        record: dict[str, str] = {"row": row.name, "setting": row.label}
        ours = results.get(row.name)
        if table.kind == "train":
            record["seeds"] = str(ours.seeds) if ours and ours.seeds else ("ref." if row.reference else MISSING)
        for metric in table.metrics:
            mine = ours.mean(metric) if ours else None
            if metric not in headline:
                record[metric] = f"{_fmt(mine)} / {_fmt(row.paper.get(metric))}"
                continue
            if table.kind != "reference":
                record[f"{metric} (ours)"] = _fmt(mine, ours.std(metric) if ours else None)
            record[f"{metric} (paper)"] = _fmt(row.paper.get(metric))
            if ref is not None:
                ref_mine = results[ref.name].mean(metric) if ref.name in results else None
                d_ours = mine - ref_mine if mine is not None and ref_mine is not None else None
                paper, ref_paper = row.paper.get(metric), ref.paper.get(metric)
                d_paper = paper - ref_paper if paper is not None and ref_paper is not None else None
                record[f"Δ{metric} (ours)"] = _fmt(d_ours, signed=True)
                record[f"Δ{metric} (paper)"] = _fmt(d_paper, signed=True)
                record[f"{metric} sign"] = "" if row is ref else _sign_agrees(d_ours, d_paper)
        records.append(record)
    return pd.DataFrame.from_records(records)


def provenance(table: Table, results: dict[str, RowResult], scale: str) -> str:
    data = sorted({r.data for r in results.values() if r.data})
    ours = f"ours: {', '.join(data)} data at scale={scale}" if data else "ours: no results yet"
    return f"Source: {table.source}. Paper: {table.paper_data}. {ours}."


def plot(table: Table, frame: pd.DataFrame, results: dict[str, RowResult], path: Path) -> None:
    """Bars of ours vs paper per metric; a line plot for tables that sweep one knob (``plot:`` key)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    metrics = headline_metrics(table)
    fig, axes = plt.subplots(1, len(metrics), figsize=(5 * len(metrics), 3.6), squeeze=False)
    for ax, metric in zip(axes[0], metrics, strict=True):
        sweep = table.plot if table.plot else None
        rows = [table.row(r) for r in sweep["rows"]] if sweep else list(table.rows)
        xs = sweep["values"] if sweep else list(range(len(rows)))
        ours = [results[r.name].mean(metric) if r.name in results else None for r in rows]
        paper = [r.paper.get(metric) for r in rows]
        nan = float("nan")
        if sweep:
            ax.plot(xs, [nan if v is None else v for v in ours], "o-", label="ours")
            ax.plot(xs, [nan if v is None else v for v in paper], "s--", label="paper")
            ax.set_xlabel(sweep["x"])
        else:
            width = 0.4
            pos = np.arange(len(rows))
            ax.bar(pos - width / 2, [0 if v is None else v for v in ours], width, label="ours")
            ax.bar(pos + width / 2, [0 if v is None else v for v in paper], width, label="paper")
            ax.set_xticks(pos, [r.name for r in rows], rotation=35, ha="right", fontsize=7)
            for x, v in zip(pos, ours, strict=True):
                if v is None:
                    ax.text(x - width / 2, 0, "n/a", ha="center", va="bottom", fontsize=6)
        ax.set_title(f"{table.name}: {metric} (%)", fontsize=9)
        ax.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _escape_latex(frame: pd.DataFrame) -> pd.DataFrame:
    replace = {"±": r"$\pm$", "Δ": r"$\Delta$", "—": "--", "_": r"\_", "%": r"\%", "&": r"\&", "θ": r"$\theta$"}
    out = frame.copy()
    out.columns = [_sub(str(c), replace) for c in out.columns]
    return out.map(lambda v: _sub(str(v), replace))


def _sub(text: str, replace: dict[str, str]) -> str:
    for old, new in replace.items():
        text = text.replace(old, new)
    return text


def write_table(table: Table, results: dict[str, RowResult], frame: pd.DataFrame, out: Path, scale: str) -> None:
    notes = [f"- `{r.name}`: {r.note}" for r in table.rows if r.note]
    details = [m for m in table.metrics if m not in headline_metrics(table)]
    if details:
        notes.append(f"- per-class columns ({', '.join(details)}) read `ours / paper` (IoU %)")
    md = [f"# {table.title}", "", provenance(table, results, scale), "",
          frame.to_markdown(index=False, disable_numparse=True), ""]
    if notes:
        md += ["Rows:", "", *notes, ""]
    md += [f"![{table.name}]({table.name}.png)", ""]
    atomic_write_text(out / f"{table.name}.md", "\n".join(md))
    atomic_write_text(out / f"{table.name}.csv", frame.to_csv(index=False))
    latex = _escape_latex(frame).to_latex(index=False, caption=_sub(table.title, {"_": r"\_", "&": r"\&"}),
                                          label=f"tab:{table.name}")
    atomic_write_text(out / f"{table.name}.tex", latex)
    plot(table, frame, results, out / f"{table.name}.png")


def sign_counts(frame: pd.DataFrame) -> tuple[int, int]:
    """(agreeing, compared) over every metric's sign column."""
    cols = [c for c in frame.columns if c.endswith(" sign")]
    values = frame[cols].to_numpy().ravel() if cols else np.array([])
    return int((values == "yes").sum()), int(np.isin(values, ["yes", "no"]).sum())


def report(scale: str = "smoke", results_dir: str | Path = "results", out: str | Path = "reports",
           tables: str = "all", ablations_dir: str | Path = ABLATIONS_DIR) -> Path:
    results_dir, out = Path(results_dir), Path(out)
    index = ["# occbench ablation reports", "",
             f"Generated by `python -m occbench.report scale={scale}` from `{results_dir}/{scale}/`. "
             "Our numbers come from the data named in each table (the synthetic benchmark unless a real "
             "dataset was configured); the paper's numbers are as printed.", "",
             "| table | source | rows with results | deltas agreeing in sign with the paper |", "|---|---|---|---|"]
    # The index lists every table, so that regenerating a few tables leaves the others' rows in it.
    selected = {table.name for table in load_tables(tables, ablations_dir)}
    for table in load_tables("all", ablations_dir):
        results = {}
        if table.kind == "train":
            results = collect(table, results_dir, scale)
        elif table.kind == "bench":
            table, results = bench_rows(table, results_dir / "bench.json")
        frame = build_frame(table, results)
        if table.name in selected:
            write_table(table, results, frame, out, scale)
        done = sum(1 for r in results.values() if r.seeds)
        agree, compared = sign_counts(frame)
        index.append(f"| [{table.name}]({table.name}.md) | {table.source} | {done}/{len(table.runnable)} | "
                     f"{agree}/{compared} |")
    atomic_write_text(out / "index.md", "\n".join(index) + "\n")
    return out / "index.md"


def main(argv: list[str] | None = None) -> None:
    options = {"scale": "smoke", "results_dir": "results", "out": "reports", "tables": "all",
               "ablations_dir": str(ABLATIONS_DIR)}
    for arg in sys.argv[1:] if argv is None else argv:
        key, sep, value = arg.partition("=")
        if not sep or key not in options:
            print(f"occbench: error: unknown argument {arg!r}; expected {', '.join(f'{k}=' for k in options)}",
                  file=sys.stderr)
            raise SystemExit(2)
        options[key] = value
    try:
        index = report(**options)
    except OccbenchError as error:
        print(f"occbench: error: {error}", file=sys.stderr)
        raise SystemExit(2) from None
    print(f"wrote {index}")


if __name__ == "__main__":
    main()
