"""Trial wall time and records of another revision's code against this tree's, on the same trials, in one run.

    .venv/bin/python benchmarks/bench_trial_revisions.py --base REV [--seeds 0 1 2 3 4 5]
        [--segmenter oracle --segmenter models/segmenters/no_aug.pt] [--rounds 1] [--out bench_revisions.json]

A git worktree of REV is made in a temporary folder. Every round runs the same trials (each seed's
contaminant scene, plus the paper-only scene of every third seed) with REV's code and with this tree's,
one after the other in fresh processes that share this environment's packages, and times each
``run_trial`` call inside the process (imports and the first diagram are not counted). It prints the
median wall seconds per trial of both, their ratio (this tree / REV), and every record that differs apart
from its timings, field by field. Both revisions must offer ``build_sorting_cell`` and
``SortingCell.run_trial`` as they are used below.

Numbers depend on machine load; the alternation keeps both revisions under the same load.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CHILD = """
import json, sys, time
from drake_systems.cell import build_sorting_cell
from drake_systems.cell_config import SortingCellConfig
segmenter, seeds = sys.argv[1], [int(s) for s in sys.argv[2].split(",")]
cell = build_sorting_cell(SortingCellConfig.preset("lab"), segmenter=segmenter)
for seed in seeds:
    for paper_only in ((False, True) if seed % 3 == 0 else (False,)):
        start = time.perf_counter()
        record = cell.run_trial(seed, paper_only=paper_only).to_dict()
        wall = time.perf_counter() - start
        record.pop("timings")
        print(json.dumps({"seed": seed, "paper_only": paper_only, "wall": wall, "record": record}), flush=True)
"""


def run_trials(tree: Path, segmenter: str, seeds: list[int]) -> list[dict]:
    env = {**os.environ, "PYTHONPATH": str(tree), "OMP_NUM_THREADS": "1"}
    done = subprocess.run([sys.executable, "-c", CHILD, segmenter, ",".join(map(str, seeds))], cwd=tree, env=env,
                          capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise SystemExit(f"error: trials in {tree} failed:\n{done.stderr[-3000:]}")
    return [json.loads(line) for line in done.stdout.splitlines() if line.startswith("{")]


def differences(a: dict, b: dict, prefix: str = "") -> list[str]:
    """The dotted fields where records ``a`` and ``b`` differ."""
    if isinstance(a, dict) and isinstance(b, dict):
        return [d for key in sorted(set(a) | set(b)) for d in differences(a.get(key), b.get(key), f"{prefix}{key}.")]
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        return [d for i, (x, y) in enumerate(zip(a, b, strict=True)) for d in differences(x, y, f"{prefix}{i}.")]
    return [] if a == b else [prefix.rstrip(".")]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--base", required=True, help="the git revision to compare with (e.g. HEAD~3)")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4, 5])
    parser.add_argument("--segmenter", action="append", default=None,
                        help="'oracle' or a checkpoint (repeatable; default: oracle)")
    parser.add_argument("--rounds", type=int, default=1)
    parser.add_argument("--out", type=Path, default=Path("bench_revisions.json"))
    args = parser.parse_args()
    segmenters = [str(Path(s).resolve()) if s != "oracle" else s for s in (args.segmenter or ["oracle"])]
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(tmp) / "base"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-q", str(base), args.base], check=True)
        try:
            walls: dict[str, list[float]] = {"base": [], "tree": []}
            report = []
            for _ in range(args.rounds):
                for segmenter in segmenters:
                    old = run_trials(base, segmenter, args.seeds)
                    new = run_trials(ROOT, segmenter, args.seeds)
                    walls["base"] += [r["wall"] for r in old]
                    walls["tree"] += [r["wall"] for r in new]
                    for a, b in zip(old, new, strict=True):
                        diff = differences(a["record"], b["record"])
                        report.append({"segmenter": Path(segmenter).name, "seed": a["seed"],
                                       "paper_only": a["paper_only"], "differs": diff,
                                       "outcome": [(r["record"]["recognized"], r["record"]["grasp_success"],
                                                    r["record"]["failure_category"]) for r in (a, b)]})
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(base)], check=False)
    base_s, tree_s = statistics.median(walls["base"]), statistics.median(walls["tree"])
    print(f"{len(walls['tree'])} trials per revision: median wall {base_s:.2f} s at {args.base}, {tree_s:.2f} s here; "
          f"ratio here / {args.base} = {tree_s / base_s:.3f}")
    same = [r for r in report if not r["differs"]]
    same_outcome = [r for r in report if r["outcome"][0] == r["outcome"][1]]
    print(f"records identical apart from timings: {len(same)}/{len(report)}; same outcome (recognized, in the "
          f"bin, failure category): {len(same_outcome)}/{len(report)}")
    for r in report:
        if r["differs"]:
            print(f"  {r['segmenter']} seed {r['seed']}{' paper-only' if r['paper_only'] else ''}: "
                  f"{', '.join(r['differs'][:8])}{' ...' if len(r['differs']) > 8 else ''}; outcome "
                  f"{r['outcome'][0]} -> {r['outcome'][1]}")
    args.out.write_text(json.dumps({"base": args.base, "median_wall_s": {"base": base_s, "tree": tree_s},
                                    "ratio": tree_s / base_s, "walls": walls, "trials": report}, indent=2))


if __name__ == "__main__":
    main()
