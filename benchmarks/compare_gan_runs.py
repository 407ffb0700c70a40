"""Compare GAN runs at equal training steps from their metrics.jsonl (same KID features and held-out set).

    .venv/bin/python benchmarks/compare_gan_runs.py RUN_A RUN_B [...] [--out DIR]

Prints, at every step that all runs measured, each run's KID, argmax contaminant share (beside the real
share) and mean mask confidence, and the KID ratio of each run to the first; writes compare.json and
compare.png (KID and contaminant share against steps) to --out (default: the first run's folder).
KIDs are comparable only when the runs used the same --kid-features segmenter and data, which is checked.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from wastegan.atomic import save_figure, write_json


def read_run(run: Path) -> tuple[dict, list[dict]]:
    metrics = run / "metrics.jsonl"
    if not metrics.is_file():
        raise SystemExit(f"error: {metrics} not found (train with train.metrics_every > 0)")
    records = [json.loads(line) for line in metrics.read_text().splitlines() if line.strip()]
    ckpt_summary = run / "summary.json"
    summary = json.loads(ckpt_summary.read_text()) if ckpt_summary.is_file() else {}
    return summary, records


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    runs = {run.name: read_run(run) for run in args.runs}
    features = {name: s.get("kid_features") for name, (s, _) in runs.items() if s}
    if len(set(features.values())) > 1:
        print(f"warning: the runs used different KID features {features}; KIDs are not comparable",
              file=sys.stderr)
    by_step = {name: {r["step"]: r for r in records} for name, (_, records) in runs.items()}
    common = sorted(set.intersection(*(set(steps) for steps in by_step.values())))
    names = list(by_step)
    rows = []
    for step in common:
        row = {"step": step}
        for name in names:
            r = by_step[name][step]
            row[name] = {"kid": r.get("kid"), "kid_std": r.get("kid_std"), "contaminant_share": r["contaminant_share"],
                         "mean_max_prob": r["mean_max_prob"]}
        first = row[names[0]]["kid"]
        for name in names[1:]:
            kid = row[name]["kid"]
            row[name]["kid_ratio_to_first"] = kid / first if kid is not None and first else None
        rows.append(row)
    real_share = next(iter(runs.values()))[1][0]["real_contaminant_share"] if common else None
    header = "| step | " + " | ".join(f"{n} KID | {n} contaminant | {n} max prob" for n in names) + " |"
    print(header)
    print("|---|" + "---|---|---|" * len(names))
    for row in rows:
        cells = []
        for n in names:
            v = row[n]
            kid = "n/a" if v["kid"] is None else f"{v['kid']:.3f}"
            cells.append(f"{kid} | {v['contaminant_share']:.3f} | {v['mean_max_prob']:.2f}")
        print(f"| {row['step']} | " + " | ".join(cells) + " |")
    if real_share is not None:
        print(f"(real contaminant share {real_share:.3f})")
    out = args.out or args.runs[0]
    write_json(out / "compare.json", {"runs": [str(r) for r in args.runs], "kid_features": features,
                                      "real_contaminant_share": real_share, "rows": rows})
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4))
    for name, (_, records) in runs.items():
        steps = [r["step"] for r in records]
        a.plot(steps, [r.get("kid") for r in records], label=name)
        b.plot(steps, [r["contaminant_share"] for r in records], label=name)
    if real_share is not None:
        b.axhline(real_share, color="k", ls="--", lw=0.8, label="real")
    a.set_title("KID vs held-out real patches")
    b.set_title("argmax contaminant share (EMA G)")
    for ax in (a, b):
        ax.set_xlabel("step")
        ax.legend()
    fig.tight_layout()
    save_figure(fig, out / "compare.png")
    print(f"wrote {out / 'compare.json'} and {out / 'compare.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
