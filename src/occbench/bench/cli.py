"""The command line of ``python -m occbench.bench`` (see :mod:`occbench.bench`)."""

from __future__ import annotations

import argparse
import datetime
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch

from occbench.bench.hotpaths import HOT_PATHS, Context
from occbench.bench.measure import machine
from occbench.bench.models import MODELS, run_model, worker
from occbench.bench.peers import MONOSCENE, MONOSCENE_SKIP, absent_line
from occbench.bench.tables import render
from occbench.utils import atomic_write_json, read_json

SCALES = ("smoke", "paper")
ROW_SECTIONS = ("models", "kernels", "data")


def efficiency_rows(models: list[dict]) -> list[dict]:
    """Rows for ``ablations/efficiency.yaml``: params (M), training memory (MB), inference s/frame."""
    rows = []
    for m in models:
        if "forward_s" not in m:
            continue
        train = m.get("train_peak_mb")
        rows.append({"name": m["name"], "scale": m["scale"], "label": m.get("description", m["name"]),
                     "params_m": round(m["params_m"], 2),
                     "memory_mb": round(train if train is not None else m["forward_peak_mb"], 1),
                     "memory_kind": f"{m['memory']} peak, {'training step' if train is not None else 'forward only'}",
                     "seconds": round(m["forward_s"], 4)})
    return rows


def run(names: list[str], scales: list[str], repeats: int, max_rss_gb: float, max_step_s: float,
        model_timeout_s: float, peers: Path | None, log: Callable[[str], None], compiled: bool = True) -> dict:
    results: dict[str, Any] = {"date": datetime.datetime.now().isoformat(timespec="seconds"), "machine": machine(),
                               "repeats": repeats, "scales": scales, "models": [], "kernels": [], "data": [],
                               "notes": []}
    if peers is not None and "vishall3d" in names:
        results["notes"].append(MONOSCENE_SKIP if MONOSCENE.find(peers) else absent_line(MONOSCENE, peers))
    for scale in scales:
        ctx = Context(scale, repeats, peers, log, results["notes"], compiled)
        for name in names:
            start = time.perf_counter()
            if name in MODELS:
                results["models"].append(run_model(name, scale, repeats, max_rss_gb, max_step_s, model_timeout_s))
            else:
                path = HOT_PATHS[name]
                results[path.section].extend(path.run(path, ctx))
            log(f"{name} @ {scale}: {time.perf_counter() - start:.1f} s")
    for section in ROW_SECTIONS:
        for row in results[section]:
            row["date"] = results["date"]
    results["efficiency"] = efficiency_rows(results["models"])
    return results


def merge_results(old: dict, new: dict) -> dict:
    """``new`` over ``old``: each row ``new`` measured again (same ``name``, ``scale`` and ``input``) replaces
    its old version, every other old row stays with the ``date`` of the run that measured it."""
    merged = {**new, "merged_runs": [*old.get("merged_runs", []),
                                     {k: old.get(k) for k in ("date", "command", "machine")}]}
    for section in ROW_SECTIONS:
        def key(r: dict) -> tuple:
            return r["name"], r["scale"], r.get("input"), r.get("optimised"), r.get("reference")

        fresh = {key(r) for r in new[section]}
        kept = [{"date": old.get("date"), **r} for r in old.get(section, []) if key(r) not in fresh]
        merged[section] = kept + new[section]
    merged["notes"] = list(dict.fromkeys([*old.get("notes", []), *new.get("notes", [])]))
    merged["efficiency"] = efficiency_rows(merged["models"])
    return merged


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    from occbench.bench import __doc__ as doc

    choices = ", ".join([*MODELS, *HOT_PATHS])
    parser = argparse.ArgumentParser(prog="python -m occbench.bench", description=doc.split("\n\n")[1],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--json", help="output JSON (default results/bench.json, with --gpu results/bench_gpu.json); "
                                       "a run with --only or --scale merges its rows into an existing file")
    parser.add_argument("--only", default="", help=f"comma-separated subset of {choices}")
    parser.add_argument("--scale", choices=SCALES, help="one scale (default: both)")
    parser.add_argument("--repeats", type=int, default=3, help="timed runs per measurement (median; default 3)")
    parser.add_argument("--peers", metavar="DIR", type=Path,
                        help="run the peers' own code from checkouts DIR/GaussTR, DIR/gsplat, DIR/MonoScene "
                             "(docs/benchmarks.md says how to fetch them); each absent one is skipped with a line")
    parser.add_argument("--gpu", action="store_true", help="the GPU group (occbench.bench.gpu) instead")
    parser.add_argument("--max-rss-gb", type=float, default=12.0, help="stop a model's process beyond this RSS")
    parser.add_argument("--max-step-s", type=float, default=120.0,
                        help="skip a paper-scale training step predicted to take longer")
    parser.add_argument("--model-timeout-s", type=float, default=900.0, help="stop a model's process after this")
    parser.add_argument("--threads", type=int, default=1,
                        help="torch CPU threads (default 1: stable timings on a shared machine)")
    parser.add_argument("--no-compiled", dest="compiled", action="store_false",
                        help="skip the kernels' torch.compile variants (each compiles for tens of seconds)")
    parser.add_argument("--show", metavar="JSON", help="print the tables of an earlier run's JSON; measure nothing")
    parser.add_argument("--markdown", action="store_true", help="print the tables as Markdown")
    parser.add_argument("--worker", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error("--repeats must be >= 1")
    if args.peers is not None and not args.peers.is_dir():
        parser.error(f"--peers {args.peers}: not a directory")
    return args


def main(argv: list[str] | None = None) -> dict | None:
    args = parse_args(argv)
    torch.set_num_threads(args.threads)
    if args.worker:
        worker(args.worker, args.repeats, args.max_step_s, Path(args.json))
        return None
    from rich.console import Console

    console = Console(width=None if sys.stdout.isatty() else 200)
    if args.show:
        try:
            results = read_json(args.show)
        except (OSError, ValueError) as error:
            raise SystemExit(f"{args.show}: cannot read benchmark results ({error})") from None
        print(render(results, args.markdown), end="")
        return results
    command = "python -m occbench.bench " + " ".join(argv if argv is not None else sys.argv[1:])
    if args.gpu:
        from occbench.bench.gpu import run_gpu

        out = Path(args.json or "results/bench_gpu.json")
        results = run_gpu(args.repeats, lambda msg: console.log(msg), args.scale or "paper")
        results["command"] = command
        atomic_write_json(out, results)
        print(render(results, args.markdown), end="")
        console.print(f"wrote {out}")
        return results
    names = [n.strip() for n in args.only.split(",") if n.strip()] or [*MODELS, *HOT_PATHS]
    unknown = [n for n in names if n not in MODELS and n not in HOT_PATHS]
    if unknown:
        raise SystemExit(f"unknown benchmark(s) {unknown}; choose from {', '.join([*MODELS, *HOT_PATHS])}")
    scales = [args.scale] if args.scale else list(SCALES)
    out = Path(args.json or "results/bench.json")
    # A subset run adds to an earlier full run instead of discarding it; an unreadable file stops it first.
    previous = None
    if (args.only or args.scale) and out.is_file():
        try:
            previous = read_json(out)
        except (OSError, ValueError) as error:
            raise SystemExit(f"{out}: cannot merge into this file ({error}); pass another --json") from None
    results = run(names, scales, args.repeats, args.max_rss_gb, args.max_step_s, args.model_timeout_s, args.peers,
                  lambda msg: console.log(msg), args.compiled)
    results["command"] = command
    print(render(results, args.markdown), end="")
    if previous is not None:
        results = merge_results(previous, results)
    atomic_write_json(out, results)
    console.print(f"{'merged into' if previous is not None else 'wrote'} {out}")
    return results
