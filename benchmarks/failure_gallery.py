"""A gallery of one segmenter's failed trials across several `sim trials` folders, for replaying failures by eye:
each panel is the trial's thumbnail (camera view | predicted classes, the grasp pixel ringed) captioned with the
stage, category and measurements its record gives. Failures are taken one per category first (most frequent
category first), then in run order, so every kind of failure shows.

    .venv/bin/python benchmarks/failure_gallery.py --trials OUT_S0 --trials OUT_S7 --trials OUT_S13 \
        --segmenter no_aug --n 10 --out docs/figures/cell_learned_failures.png

Prints one line per panel (folder, run, category, detail) to compare with the pictures.
"""

from __future__ import annotations

import argparse
import json
from collections import Counter
from pathlib import Path

from drake_systems.trials.report import montage


def failures(folder: Path, segmenter: str) -> list[dict]:
    """The segmenter's finished, failed runs of ``folder``'s results.jsonl, thumbnails as absolute paths."""
    rows = []
    for line in (folder / "results.jsonl").read_text().splitlines():
        row = json.loads(line)
        failed = row["picked"] if row["paper_only"] else not row["grasp_success"]
        if row["segmenter"] == segmenter and row["status"] == "ok" and failed and row.get("thumbnail"):
            rows.append({**row, "thumbnail": str((folder / row["thumbnail"]).resolve()),
                         "run_id": f"{folder.name}/{row['run_id']}"})
    return rows


def choose(rows: list[dict], n: int) -> list[dict]:
    """One failure per category (most frequent first), then the rest in order, ``n`` in all."""
    counts = Counter(r.get("failure_category") for r in rows)
    first = [next(r for r in rows if r.get("failure_category") == c) for c, _ in counts.most_common()]
    rest = [r for r in rows if r not in first]
    return (first + rest)[:n]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--trials", type=Path, action="append", required=True, help="a `sim trials` --out folder")
    parser.add_argument("--segmenter", required=True, help="the segmenter's name in the batch")
    parser.add_argument("--n", type=int, default=10)
    parser.add_argument("--out", type=Path, required=True, help="PNG to write")
    args = parser.parse_args(argv)
    rows = choose([r for folder in args.trials for r in failures(folder, args.segmenter)], args.n)
    for r in rows:
        print(f"{r['run_id']}: {r.get('failure_category')}: {r.get('failure_detail')}")
    if not montage(rows, Path("/"), f"{args.segmenter}: {len(rows)} failures", args.out, successes=0,
                   failures=len(rows), columns=5):
        print("no failure with a thumbnail")
        return 1
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
