"""A held-out benchmark in sets: run ``scripts/family_benchmark.py`` set by set, and pool the sets.

The issue-22 targets are measured on 1024 held-out problems per family, and a strong reference
search costs about 25 minutes of one core per 64 monkey problems: too long for one sitting of a
2-core machine. So the problems are drawn as sets of ``--problems`` (64) with one seed each; every
finished set is one JSON record (written whole, or not at all) in a folder, and a stopped run
resumes at the first set without one. ``pool`` checks that the sets were measured alike (the same
surrogates, reference, solver and compositions; distinct seeds) and gives the figures of all their
problems together, from the per-problem records of each set::

    PYTHONPATH=. python scripts/held_out.py run docs/benchmarks/held-out/monkey_posture --seeds 818181 919191 \\
        -- surrogate/artifacts/monkey_posture --problems 64 --start 20 --step 20 --reference-k 32 \\
        --reference-hops 2 --reference-hop-k 8 --flip alpha --warm-hops 1 --warm-hop-k 4 \\
        --only-composition --dense-bound-in-solver
    PYTHONPATH=. python scripts/held_out.py pool docs/benchmarks/held-out/monkey_posture --json OUT.json

``run`` passes everything after ``--`` to the benchmark, adding ``--seed``, ``--json`` (the folder's
``<seed>.json``) and ``--reference-cache`` (``build/held-out/<folder name>/<seed>.pt``, so a set stopped
after its reference resumes at its warm solves). The folder's ``settings.json`` holds those arguments;
a run with other arguments into the same folder is refused (its sets would not pool), and so is one
whose surrogate files (``<stem>.onnx``, ``<stem>.pt``) differ from those the folder's sets were measured
with (their sha256, also in settings.json; a network retrained in place keeps its path).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
from pathlib import Path

import numpy as np

REACH = 1e-6  # as scripts/family_benchmark.py: within 1e-6 relative of the reference, or lower
SETTINGS = "settings.json"
# the record's entries that pool: the warm solves measured per problem (scripts/family_benchmark.py)
ENTRIES = (
    "warm",
    "with_hopping",
    "with_flip",
    "with_flip_and_hopping",
    "with_mirror",
    "with_mirror_best_k",
    "with_labels",
    "with_fallback",  # not the benchmark's: scripts/fallback_study.py adds it to records it pools
)
OWN_ARGS = ("--seed", "--json", "--reference-cache")


def run(folder: Path, seeds: list[int], benchmark_args: list[str], cache_root: Path) -> int:
    """Every seed's set in turn, skipping those with a record; returns the number measured now."""
    for arg in benchmark_args:
        if arg.split("=")[0] in OWN_ARGS:
            raise SystemExit(f"held_out run: {arg.split('=')[0]} is set per set by this script; leave it out")
    if len(set(seeds)) != len(seeds):
        raise SystemExit(f"held_out run: --seeds must be distinct, got {seeds}")
    folder.mkdir(parents=True, exist_ok=True)
    settings = folder / SETTINGS
    files = surrogate_files(benchmark_args)
    if settings.is_file():
        saved = json.loads(settings.read_text())
        if saved["benchmark_args"] != benchmark_args:
            raise SystemExit(
                f"held_out run: {folder} holds sets measured with {' '.join(saved['benchmark_args'])}; this run "
                f"has {' '.join(benchmark_args)} (use another folder)"
            )
        if "files_sha256" not in saved:  # a folder begun before the files were recorded
            print(f"held_out run: {settings} gains the surrogates' sha256 of now", flush=True)
            _write_settings(settings, {**saved, "files_sha256": files})
        elif saved["files_sha256"] != files:
            changed = sorted(
                f"{stem}.{ext}"
                for stem in files
                for ext in files[stem]
                if saved["files_sha256"].get(stem, {}).get(ext) != files[stem][ext]
            )
            raise SystemExit(
                f"held_out run: {folder}'s sets were measured with other surrogate files than these "
                f"({', '.join(changed)} changed since; use another folder)"
            )
    else:
        _write_settings(settings, {"benchmark_args": benchmark_args, "files_sha256": files})
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import family_benchmark

    done = 0
    for seed in seeds:
        record = folder / f"{seed}.json"
        if record.is_file():
            print(f"set {seed}: {record} exists, skipped", flush=True)
            continue
        cache = cache_root / folder.name / f"{seed}.pt"
        print(f"set {seed}: measuring into {record}", flush=True)
        family_benchmark.main(
            [*benchmark_args, "--seed", str(seed), "--json", str(record), "--reference-cache", str(cache)]
        )
        done += 1
    return done


def surrogate_files(benchmark_args: list[str]) -> dict[str, dict[str, str]]:
    """The sha256 of each surrogate's ``.onnx`` and ``.pt`` (the stems: the benchmark's arguments
    before its first option), as ``{stem: {"onnx": ..., "pt": ...}}``."""
    stems = []
    for arg in benchmark_args:
        if arg.startswith("-"):
            break
        stems.append(arg)
    out = {}
    for stem in stems:
        out[stem] = {}
        for ext in ("onnx", "pt"):
            path = Path(f"{stem}.{ext}")
            if not path.is_file():
                raise SystemExit(f"held_out run: surrogate {stem!r}: no file {path}")
            out[stem][ext] = hashlib.sha256(path.read_bytes()).hexdigest()
    return out


def _write_settings(settings: Path, record: dict) -> None:
    partial = settings.with_name(SETTINGS + ".partial")
    partial.write_text(json.dumps(record, indent=2) + "\n")
    os.replace(partial, settings)


def _entry(surrogate: dict, name: str) -> dict:
    """One composition of a surrogate's record: its search, wall and per-problem record (the plain
    hypothesis start, ``warm``, keeps its figures beside the surrogate's own, as the benchmark writes it)."""
    if name == "warm":
        return {
            "search": "solve_hypotheses: the zero start and the K hypotheses",
            "wall_s": surrogate["warm"]["wall_s"],
            "per_problem": surrogate["per_problem"],
        }
    return surrogate[name]


def _quantiles(values: list[float]) -> dict:
    if not values:
        return {"rows": 0, "median": None, "p95": None, "max": None}
    a = np.asarray(values, dtype=np.float64)
    return {
        "rows": int(a.size),
        "median": float(np.median(a)),
        "p95": float(np.quantile(a, 0.95)),
        "max": float(a.max()),
    }


def _same(records: dict[int, dict], get, what: str):
    values = {seed: get(r) for seed, r in records.items()}
    first = next(iter(values.values()))
    for seed, value in values.items():
        if value != first:
            raise ValueError(f"set {seed}: {what} is {value!r}, other sets have {first!r}: they do not pool")
    return first


def pool(records: dict[int, dict]) -> dict:
    """The pooled figures of sets (``{seed: the benchmark's JSON record}``), from their per-problem
    records. Raises ``ValueError`` when the sets were not measured alike or lack per-problem records."""
    if not records:
        raise ValueError("no sets to pool")
    for seed, r in records.items():
        if r.get("seed") != seed:
            raise ValueError(f"set {seed}: its record is of seed {r.get('seed')}")
        if "per_problem" not in r:
            raise ValueError(
                f"set {seed}: no per-problem record (measured before scripts/family_benchmark.py kept one)"
            )
    for key in ("model", "problems", "max_iterations", "solver_max_dense_residual", "max_dense_residual"):
        _same(records, lambda r: r.get(key), key)
    search = _same(records, lambda r: r["reference"]["search"], "the reference search")
    stems = _same(records, lambda r: [s["stem"] for s in r["surrogates"]], "the surrogates")
    # the same networks, not only the same paths: their validation figures and training rows, and the
    # files' sha256 in the sets that record them (the benchmark has since the sixteenth session)
    _same(
        records,
        lambda r: [(s.get("validation"), s.get("training_rows")) for s in r["surrogates"]],
        "the surrogates' validation figures and training rows",
    )
    hashed = {seed: r for seed, r in records.items() if all("sha256" in s for s in r["surrogates"])}
    if hashed:
        _same(hashed, lambda r: [s["sha256"] for s in r["surrogates"]], "the surrogates' sha256")
    ref = [e for r in records.values() for e in r["per_problem"]["reference"]["effort"]]
    cold = [e for r in records.values() for e in r["per_problem"]["cold"]["effort"]]
    wall = {name: sum(r[name]["wall_s"] for r in records.values()) for name in ("reference", "cold")}
    out = {
        "sets": sorted(records),
        "problems": len(ref),
        "model": next(iter(records.values()))["model"],  # the same in every set (checked above)
        "reference": {
            "search": search,
            "converged": sum(e is not None for e in ref),
            "starts": sum(r["reference"]["starts"] for r in records.values()),
            "wall_s": wall["reference"],
        },
        "cold": {"converged": sum(e is not None for e in cold), "wall_s": wall["cold"]},
        "load_average_start": [r["load_average_start"][0] for r in records.values()],
        "surrogates": [],
    }
    for i, stem in enumerate(stems):
        entries = _same(
            records, lambda r: [k for k in ENTRIES if k in r["surrogates"][i]], f"the compositions of {stem}"
        )
        pooled = {"stem": stem}
        for name in entries:
            parts = [(r, _entry(r["surrogates"][i], name)) for r in records.values()]
            effort = [e for _, p in parts for e in p["per_problem"]["effort"]]
            iterations = [n for _, p in parts for n in p["per_problem"]["iterations"]]
            reached = [x for _, p in parts for x in p["per_problem"]["reached"]]
            warm_wall = sum(p["wall_s"] for _, p in parts)
            excess = [e / f - 1 for e, f, x in zip(effort, ref, reached) if not x and e is not None and f is not None]
            lower = sum(e is not None and f is not None and e < f * (1 - REACH) for e, f in zip(effort, ref))
            worse = sum(
                e is not None and c is not None and e > c * (1 + 1e-9) or (e is None and c is not None)
                for e, c in zip(effort, cold)
            )
            pooled[name] = {
                "search": _same(
                    {s: _entry(r["surrogates"][i], name) for s, r in records.items()},
                    lambda p: p["search"],
                    f"{stem} {name}",
                ),
                "reaches_reference": sum(reached),
                "reaches_reference_per_set": [sum(p["per_problem"]["reached"]) for _, p in parts],
                "reaches_reference_fraction": sum(reached) / len(reached),
                "strictly_lower_than_reference": lower,
                "converged": sum(e is not None for e in effort),
                "converged_fraction": sum(e is not None for e in effort) / len(effort),
                "iterations_median": float(np.median(iterations)),
                "iterations_p90": float(np.quantile(iterations, 0.9)),
                "iterations_max": int(max(iterations)),
                "worse_than_cold": worse,
                "misses": {
                    "count": len(reached) - sum(reached),
                    "converged": len(excess),
                    "excess_median": float(np.median(excess)) if excess else None,
                    "excess_max": float(max(excess)) if excess else None,
                },
                "wall_s": warm_wall,
                "wall_ratio_reference_over_warm": wall["reference"] / warm_wall,
                "wall_ratio_cold_over_warm": wall["cold"] / warm_wall,
                "wall_ratio_reference_over_warm_per_set": {
                    "min": min(r["reference"]["wall_s"] / p["wall_s"] for r, p in parts),
                    "max": max(r["reference"]["wall_s"] / p["wall_s"] for r, p in parts),
                },
            }
        for name in ("raw_best_hypothesis", "raw_best_hypothesis_vs_its_own_solve"):
            rows = [r["surrogates"][i].get(name, {}) for r in records.values()]
            angle = [a for x in rows for a in x.get("angle_error_per_problem", []) if a is not None]
            violation = [v for x in rows for v in x.get("violation_per_problem", [])]
            pooled[name] = {"angle_error": _quantiles(angle), "violation": _quantiles(violation)}
        onnx = [r["surrogates"][i]["onnx_batch1"]["median_us"] for r in records.values()]
        pooled["onnx_batch1_median_us"] = {"median_of_sets": float(np.median(onnx)), "max_of_sets": max(onnx)}
        out["surrogates"].append(pooled)
    return out


def read_folder(folder: Path) -> dict[int, dict]:
    """``{seed: record}`` of a folder's finished sets (``<seed>.json``)."""
    records = {}
    for path in sorted(folder.glob("*.json")):
        if path.name == SETTINGS or not path.stem.isdigit():
            continue
        records[int(path.stem)] = json.loads(path.read_text())
    return records


def table(pooled: dict) -> str:
    """The pooled figures as a markdown table (one row per surrogate and composition)."""
    n = pooled["problems"]
    lines = [
        f"{len(pooled['sets'])} sets, {n} problems; reference converged {pooled['reference']['converged']}, "
        f"cold {pooled['cold']['converged']}; reference {pooled['reference']['wall_s']:.0f} s, cold "
        f"{pooled['cold']['wall_s']:.0f} s",
        "",
        "| surrogate | start | reaches the reference | converged | kept median / p90 / max iterations | "
        "misses: excess median / max | ref / warm (sets' range) | cold / warm | worse than cold |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for s in pooled["surrogates"]:
        for name in ENTRIES:
            if name not in s:
                continue
            e = s[name]
            m = e["misses"]
            excess = (
                "-" if m["excess_median"] is None else f"{100 * m['excess_median']:.1f}% / {100 * m['excess_max']:.0f}%"
            )
            per_set = e["reaches_reference_per_set"]
            reach = (
                f"{e['reaches_reference']} of {n} ({100 * e['reaches_reference_fraction']:.1f}%; sets "
                f"{min(per_set)}-{max(per_set)})"
            )
            lines.append(
                f"| {s['stem']} | {name} | {reach} "
                f"| {e['converged']} ({100 * e['converged_fraction']:.1f}%) | {e['iterations_median']:g} / "
                f"{e['iterations_p90']:g} / {e['iterations_max']} | {excess} | "
                f"{e['wall_ratio_reference_over_warm']:.1f}x ({e['wall_ratio_reference_over_warm_per_set']['min']:.1f}-"
                f"{e['wall_ratio_reference_over_warm_per_set']['max']:.1f}) | {e['wall_ratio_cold_over_warm']:.2f}x "
                f"| {e['worse_than_cold']} |"
            )
        raw = s["raw_best_hypothesis"]
        own = s["raw_best_hypothesis_vs_its_own_solve"]
        lines.append("")
        lines.append(
            f"{s['stem']}: raw best hypothesis against the reference {raw['angle_error']['median']:.3g} / "
            f"{raw['angle_error']['p95']:.3g} rad (median / p95, {raw['angle_error']['rows']} rows), against its own "
            f"solve {own['angle_error']['median']:.3g} / {own['angle_error']['p95']:.3g}; max|A_p| at the nodes "
            f"{raw['violation']['median']:.3g} / {raw['violation']['p95']:.3g}; ONNX batch 1 "
            f"{s['onnx_batch1_median_us']['median_of_sets']:.1f} us (median of the sets)"
        )
    return "\n".join(lines)


def parse_args(argv=None) -> tuple[argparse.Namespace, list[str]]:
    """The command line (``argv``: default ``sys.argv[1:]``): the script's own arguments, and those after
    ``--`` (the benchmark's, for ``run``)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    passed: list[str] = []
    if "--" in argv:
        cut = argv.index("--")
        argv, passed = argv[:cut], argv[cut + 1 :]
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="measure the sets without a record (arguments for the benchmark after --)")
    r.add_argument("folder", type=Path)
    r.add_argument("--seeds", type=int, nargs="+", required=True, help="one held-out draw per set")
    r.add_argument("--cache-root", type=Path, default=Path("build/held-out"), help="where the references are cached")
    p = sub.add_parser("pool", help="the figures of a folder's sets together")
    p.add_argument("folder", type=Path)
    p.add_argument("--json", type=Path, default=None)
    args = parser.parse_args(argv)
    if args.command == "run" and not passed:
        parser.error("run: give the benchmark's arguments after --")
    if args.command == "pool" and passed:
        parser.error("pool: takes no arguments after --")
    return args, passed


def main(argv=None) -> int:
    args, passed = parse_args(argv)
    if args.command == "run":
        measured = run(args.folder, args.seeds, passed, args.cache_root)
        print(f"{measured} sets measured now", flush=True)
        return 0
    try:
        pooled = pool(read_folder(args.folder))
    except ValueError as e:
        raise SystemExit(f"held_out pool: {e}") from None
    settings = json.loads((args.folder / SETTINGS).read_text())
    pooled["benchmark_args"] = settings["benchmark_args"]
    pooled["files_sha256"] = settings.get("files_sha256")
    print(table(pooled))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(pooled, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
