"""The augmentation-ratio study (the paper's evaluation figure): test mIoU versus synthetic ratio.

One segmenter per cell (model, synthetic source, ratio, seed). Ratio 0 is the real-only cell, trained
once per (model, seed) and shared by every source (each source's line starts from it). Every cell
trains from scratch, unless ``finetune``: then a cell at ratio > 0 starts from the real-only
checkpoint of the same model and seed and trains the same schedule on real + synthetic.

Output folder:

    sweep.json                  the study's fixed settings (a re-run must match; cells may be added)
    cells/MODEL/SOURCE/ratio_R/seed_S/   a training run folder + test.json (the cell's test metrics)
    results.json, results.md    every cell, and per (model, source, ratio) the mean ± std over seeds
    miou_vs_ratio[_TEST].png    one panel per model, one line per source, real-only point at 0
    class_frequencies.png/.json real vs each synthetic set (log scale)

Resumable: a cell with its test.json is done and skipped; a cell with a partial run resumes it.

Executors: ``local`` (the default) trains the cells one after another in this process; ``ray`` runs
each cell as a Ray task asking for ``gpus_per_cell`` GPUs (``num_gpus``; fractions share a GPU, 0 runs
on CPUs) and one CPU, on a local Ray or the cluster at ``address``, so the cells spread over the GPUs
of a machine or a cluster. Ray gives each task its GPUs through CUDA_VISIBLE_DEVICES, so ``device``
``auto`` (or ``cuda``) there means the task's GPU. A fine-tuned cell waits for its real-only cell. The
workers write their cells' folders themselves: on a cluster OUT must be on a file system every node
shares. A cell's result does not depend on the executor (same seed, same single thread per cell).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from wastegan.atomic import save_figure, write_json, write_text
from wastegan.classes import CLASS_NAMES
from wastegan.config import to_dict
from wastegan.data.layout import list_frames
from wastegan.data.stats import class_frequencies, plot_class_frequencies
from wastegan.locking import FolderInUse, folder_lock
from wastegan.remote import check_gpus, one_thread, ray_session, wait_all
from wastegan.seg.data import check_synthetic_compatible
from wastegan.seg.models import canonical_arch, canonical_encoder, model_slug
from wastegan.seg.train import RunFolderError, TrainConfig, recorded_config, train_segmenter

REAL_ONLY = "real"
EXECUTORS = ("local", "ray")
PRIMARY_TEST = "test"


@dataclasses.dataclass(frozen=True)
class Cell:
    arch: str
    encoder: str
    source: str  # REAL_ONLY for ratio 0
    ratio: float
    seed: int

    @property
    def model(self) -> str:
        return model_slug(self.arch, self.encoder)

    def folder(self, out: Path) -> Path:
        return out / "cells" / self.model / self.source / f"ratio_{self.ratio:g}" / f"seed_{self.seed}"


def parse_models(models: list[str] | None, cfg: TrainConfig) -> list[tuple[str, str]]:
    """``["Unet:resnet50", ...]`` -> [(arch, encoder)]; None -> the config's model."""
    if not models:
        return [(cfg.arch, cfg.encoder)]
    parsed = []
    for item in models:
        arch, sep, encoder = item.partition(":")
        if not sep:
            raise ValueError(f"model {item!r}: expected ARCH:ENCODER, e.g. DeepLabV3Plus:tu-mobilenetv3_large_100")
        parsed.append((canonical_arch(arch), canonical_encoder(encoder)))
    return parsed


def plan_cells(models: list[tuple[str, str]], sources: dict[str, str], ratios: list[float],
               seeds: list[int]) -> list[Cell]:
    """Real-only cell first for each (model, seed), then every (source, ratio > 0)."""
    cells = []
    for arch, encoder in models:
        for seed in seeds:
            cells.append(Cell(arch, encoder, REAL_ONLY, 0.0, seed))
            cells += [Cell(arch, encoder, name, float(r), seed) for name in sources for r in ratios if r > 0]
    return cells


def _check_inputs(real: Path, sources: dict[str, Path], ratios: list[float], tests: dict[str, Path],
                  scale: int, crop: int) -> None:
    """Everything that can be wrong with the inputs, before any cell trains."""
    if any(not math.isfinite(r) or r < 0 for r in ratios):
        raise ValueError(f"ratios must be finite and >= 0, got {ratios}")
    if REAL_ONLY in sources:
        raise ValueError(f"synthetic source name {REAL_ONLY!r} is reserved for the real-only cells")
    list_frames(real, "train")
    for root in tests.values():
        list_frames(root, "test")
    if any(r > 0 for r in ratios):
        for root in sources.values():
            check_synthetic_compatible(root, scale, crop)


def _check_sweep_record(out: Path, record: dict[str, Any]) -> None:
    """A re-run must use the same training config, real set, tests and finetune mode; new sources,
    ratios, seeds and models are fine, but a source name may not change its root."""
    path = out / "sweep.json"
    if not path.is_file():
        if out.exists() and any(out.iterdir()):
            raise RunFolderError(f"{out}: exists, is not empty and holds no sweep.json; refusing to write into it")
        return
    saved = json.loads(path.read_text())
    saved["config"] = recorded_config(saved.get("config", {}), record["config"])
    for key in ("config", "real", "tests", "finetune"):
        if saved.get(key) != record.get(key):
            raise RunFolderError(f"{path}: the sweep there used {key}={saved.get(key)!r}, this run has "
                                 f"{record.get(key)!r}; use another --out")
    for name, root in record["sources"].items():
        if name in saved.get("sources", {}) and saved["sources"][name] != root:
            raise RunFolderError(f"{path}: source {name!r} was {saved['sources'][name]}, now {root}")


def aggregate(cells: list[dict[str, Any]], test: str) -> list[dict[str, Any]]:
    """Mean ± std (sample std, ddof=1; 0 for one seed) of test mIoU per (model, source, ratio)."""
    groups: dict[tuple, list[dict]] = {}
    for c in cells:
        if c["metrics"].get(test) is not None:
            groups.setdefault((c["model"], c["source"], c["ratio"]), []).append(c)
    rows = []
    # Real-only first within each model, then sources by name and ratio.
    for (model, source, ratio), members in sorted(groups.items(), key=lambda kv: (kv[0][0], kv[0][1] != REAL_ONLY,
                                                                                  kv[0][1], kv[0][2])):
        mious = np.array([m["metrics"][test]["miou"] for m in members], dtype=np.float64)
        per_class = {}
        for name in CLASS_NAMES:
            vals = [m["metrics"][test]["iou"].get(name) for m in members]
            vals = [v for v in vals if v is not None]
            per_class[name] = float(np.mean(vals)) if vals else None
        rows.append({
            "model": model, "source": source, "ratio": ratio, "test": test,
            "seeds": sorted(m["seed"] for m in members), "n": len(members),
            "miou_mean": float(mious.mean()), "miou_std": float(mious.std(ddof=1)) if len(mious) > 1 else 0.0,
            "iou_mean": per_class,
        })
    baseline = {r["model"]: r["miou_mean"] for r in rows if r["source"] == REAL_ONLY}
    for r in rows:
        r["delta_vs_real_only"] = r["miou_mean"] - baseline[r["model"]] if r["model"] in baseline else None
    return rows


def markdown_results(rows_by_test: dict[str, list[dict[str, Any]]], record: dict[str, Any]) -> str:
    start = "fine-tuned from the real-only cell" if record["finetune"] else "from scratch"
    lines = ["# Segmentation mIoU versus synthetic augmentation ratio", "",
             f"Real set: `{record['real']}`; each cell trained {record['config']['epochs']} epochs at "
             f"scale {record['config']['scale']} on {record['config']['crop']}² crops ({start}). "
             "mIoU over the 5 classes from one confusion matrix per test split; mean ± sample std over seeds; "
             "IoU per class averaged over seeds.", ""]
    for test, rows in rows_by_test.items():
        lines += [f"## Test set `{test}`", "",
                  "| model | source | ratio | mIoU | Δ vs real-only | seeds | " + " | ".join(CLASS_NAMES) + " |",
                  "|---|---|---|---|---|---|" + "---|" * len(CLASS_NAMES)]
        for r in rows:
            d = r["delta_vs_real_only"]
            delta = "—" if r["source"] == REAL_ONLY or d is None else f"{d:+.4f}"
            ious = " | ".join("n/a" if r["iou_mean"][c] is None else f"{r['iou_mean'][c]:.3f}" for c in CLASS_NAMES)
            lines.append(f"| {r['model']} | {r['source']} | {r['ratio']:g} | {r['miou_mean']:.4f} ± "
                         f"{r['miou_std']:.4f} | {delta} | {r['n']} | {ious} |")
        lines.append("")
    return "\n".join(lines)


def plot_miou_vs_ratio(rows: list[dict[str, Any]], out: str | os.PathLike, title: str) -> Path:
    """One panel per model; one line per synthetic source from the real-only point at ratio 0."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    models = sorted({r["model"] for r in rows})
    fig, axes = plt.subplots(1, len(models), figsize=(6 * len(models), 4), squeeze=False)
    for ax, model in zip(axes[0], models):
        mine = [r for r in rows if r["model"] == model]
        base = [r for r in mine if r["source"] == REAL_ONLY]
        sources = sorted({r["source"] for r in mine} - {REAL_ONLY})
        for source in sources:
            pts = base + sorted((r for r in mine if r["source"] == source), key=lambda r: r["ratio"])
            ax.errorbar([p["ratio"] for p in pts], [p["miou_mean"] for p in pts], yerr=[p["miou_std"] for p in pts],
                        marker="o", capsize=3, label=source)
        if base:
            ax.scatter([0], [base[0]["miou_mean"]], color="black", zorder=5, label="real only")
        ax.set_xscale("symlog", linthresh=1.0)
        ticks = sorted({r["ratio"] for r in mine})
        ax.set_xticks(ticks, [f"{t:g}" for t in ticks])
        ax.minorticks_off()
        ax.set_xlabel("synthetic ratio (× real frames)")
        ax.set_ylabel("test mIoU")
        ax.set_title(model, fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend()
    fig.suptitle(title)
    fig.tight_layout()
    return save_figure(fig, out)


def run_cell(cfg: TrainConfig, cell: Cell, out: Path, real: Path, sources: dict[str, Path], tests: dict[str, Path],
             finetune: bool, progress: bool = True, device: str = "cpu") -> dict[str, Any]:
    """Train and test one cell under its folder's lock (``FolderInUse`` while another sweep job trains it);
    writes its run folder and test.json, returns the test.json content."""
    folder = cell.folder(out)
    with folder_lock(folder, option=f"sweep cell {folder}"):
        return _run_cell_locked(cfg, cell, folder, out, real, sources, tests, finetune, progress, device)


def _run_cell_locked(cfg: TrainConfig, cell: Cell, folder: Path, out: Path, real: Path, sources: dict[str, Path],
                     tests: dict[str, Path], finetune: bool, progress: bool, device: str) -> dict[str, Any]:
    from wastegan.seg.eval import evaluate

    cell_cfg = dataclasses.replace(cfg.for_model(cell.arch, cell.encoder), seed=cell.seed)
    init = None
    if finetune and cell.ratio > 0:
        init = Cell(cell.arch, cell.encoder, REAL_ONLY, 0.0, cell.seed).folder(out) / "best.pt"
    summary = train_segmenter(cell_cfg, real, folder, synthetic=sources.get(cell.source), ratio=cell.ratio,
                              resume=True, init_from=init, progress=progress, device=device)
    metrics = {name: evaluate(folder / "best.pt", root, "test", progress=progress, device=device)
               for name, root in tests.items()}
    for m in metrics.values():
        m.pop("confusion_matrix", None)
    result = {**dataclasses.asdict(cell), "model": cell.model, "run": str(folder),
              "val_miou": summary["best_val_miou"], "train_seconds": summary["train_seconds"],
              "n_synthetic": summary["data"]["n_synthetic"],
              "synthetic_with_replacement": summary["data"]["synthetic_with_replacement"], "metrics": metrics,
              "device": summary.get("device")}
    write_json(folder / "test.json", result)
    return result


def run_sweep(cfg: TrainConfig, real: str | os.PathLike, sources: dict[str, str | os.PathLike],
              ratios: list[float], out: str | os.PathLike, models: list[str] | None = None,
              seeds: list[int] | tuple[int, ...] = (0,), finetune: bool = False,
              extra_tests: dict[str, str | os.PathLike] | None = None, progress: bool = True,
              device: str = "cpu", executor: str = "local", gpus_per_cell: float = 1.0,
              address: str | None = None) -> dict[str, Any]:
    """Train and evaluate every cell not yet done; write results, tables and plots (module docstring)."""
    if executor not in EXECUTORS:
        raise ValueError(f"--executor must be one of {', '.join(EXECUTORS)}, got {executor!r}")
    if executor == "local" and address is not None:
        raise ValueError("--address only applies to --executor ray")
    if not (math.isfinite(gpus_per_cell) and gpus_per_cell >= 0):
        raise ValueError(f"--gpus-per-cell must be >= 0, got {gpus_per_cell}")
    if executor == "local":
        from wastegan.device import resolve_device

        resolve_device(device)  # a device that cannot be used fails before any cell trains
    cfg = cfg.validate()
    real, out = Path(real), Path(out)
    src = {name: Path(root) for name, root in sources.items()}
    tests = {PRIMARY_TEST: real, **{name: Path(root) for name, root in (extra_tests or {}).items()}}
    model_list = parse_models(models, cfg)
    _check_inputs(real, src, ratios, tests, cfg.scale, cfg.crop)
    record = {"config": {k: v for k, v in to_dict(cfg).items() if k not in ("arch", "encoder", "seed")},
              "real": str(real), "tests": {k: str(v) for k, v in tests.items()}, "finetune": finetune,
              "sources": {k: str(v) for k, v in src.items()}}
    _check_sweep_record(out, record)
    if (out / "sweep.json").is_file():
        saved = json.loads((out / "sweep.json").read_text())
        record["sources"] = {**saved.get("sources", {}), **record["sources"]}
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "sweep.json", record)

    cells = plan_cells(model_list, {k: str(v) for k, v in src.items()}, ratios, list(seeds))
    finished: dict[int, dict[str, Any]] = {}  # plan index -> test.json; results list the cells in plan order
    todo: list[tuple[int, Cell]] = []
    for index, cell in enumerate(cells):
        result_path = cell.folder(out) / "test.json"
        if result_path.is_file():
            finished[index] = json.loads(result_path.read_text())
        else:
            todo.append((index, cell))

    def done() -> list[dict[str, Any]]:
        return [finished[i] for i in sorted(finished)]

    if executor == "local":
        for index, cell in todo:
            print(f"[{index + 1}/{len(cells)}] {cell.model} source={cell.source} ratio={cell.ratio:g} seed={cell.seed}")
            try:
                finished[index] = run_cell(cfg, cell, out, real, src, tests, finetune, progress, device)
            except FolderInUse as busy:  # another sweep job into the same folder trains this cell now
                print(f"skipped: {busy}")
                continue
            _write_results(out, record, done(), tests)
    else:

        for index, result in run_cells_on_ray(cfg, todo, len(cells), out, real, src, tests, finetune, device,
                                              gpus_per_cell, address):
            finished[index] = result
            _write_results(out, record, done(), tests)

    results = _write_results(out, record, done(), tests, plots=True)
    series = {REAL_ONLY: class_frequencies(real, ("train",))}
    series.update({name: class_frequencies(root) for name, root in src.items()})
    write_json(out / "class_frequencies.json", series)
    plot_class_frequencies(series, out / "class_frequencies.png", title="class pixel frequency: real vs synthetic")
    return results


def _write_results(out: Path, record: dict[str, Any], cells: list[dict[str, Any]], tests: dict[str, Path],
                   plots: bool = False) -> dict[str, Any]:
    rows_by_test = {name: aggregate(cells, name) for name in tests}
    results = {"sweep": record, "cells": cells, "summary": rows_by_test}
    write_json(out / "results.json", results)
    write_text(out / "results.md", markdown_results(rows_by_test, record))
    if plots:
        for name, rows in rows_by_test.items():
            if rows:
                suffix = "" if name == PRIMARY_TEST else f"_{name}"
                where = "real test split" if name == PRIMARY_TEST else f"test split of {name}"
                plot_miou_vs_ratio(rows, out / f"miou_vs_ratio{suffix}.png", f"mIoU vs synthetic ratio ({where})")
    return results


# --- cells as Ray tasks (wastegan.remote's helpers) -------------------------------------------------

def _cell_task(cfg: dict, cell: dict, out: str, real: str, sources: dict, tests: dict, finetune: bool, device: str,
               after: Any = None) -> dict:
    """One sweep cell in a Ray worker (``after``: the real-only cell it starts from, already finished)."""
    from wastegan.config import from_dict

    one_thread()
    return run_cell(from_dict(TrainConfig, cfg), Cell(**cell), Path(out), Path(real),
                    {k: Path(v) for k, v in sources.items()}, {k: Path(v) for k, v in tests.items()}, finetune,
                    progress=False, device=device)


def run_cells_on_ray(cfg, todo: list, total: int, out: Path, real: Path, sources: dict[str, Path],
                     tests: dict[str, Path], finetune: bool, device: str = "auto", gpus_per_cell: float = 1.0,
                     address: str | None = None) -> Iterator[tuple[int, dict]]:
    """Run ``todo`` ([(plan index, Cell)]) as Ray tasks; yield (plan index, test.json) as they finish."""
    with ray_session(address) as ray:
        check_gpus(ray, gpus_per_cell, "--gpus-per-cell")
        task = ray.remote(num_gpus=gpus_per_cell, num_cpus=1, max_retries=0)(_cell_task)
        common = dict(cfg=to_dict(cfg), out=str(out), real=str(real), sources={k: str(v) for k, v in sources.items()},
                      tests={k: str(v) for k, v in tests.items()}, finetune=finetune, device=device)
        base: dict[tuple, Any] = {}
        refs: dict[Any, tuple[int, Any]] = {}
        # real-only cells first: a fine-tuned cell takes its real-only cell's result as an argument, so Ray
        # starts it when that one has finished
        for index, cell in sorted(todo, key=lambda item: (item[1].source != REAL_ONLY, item[0])):
            key = (cell.arch, cell.encoder, cell.seed)
            after = base.get(key) if finetune and cell.ratio > 0 else None
            ref = task.remote(cell=dataclasses.asdict(cell), after=after, **common)
            if cell.source == REAL_ONLY:
                base[key] = ref
            refs[ref] = (index, cell)
        print(f"ray: {len(refs)} cell(s) submitted, {gpus_per_cell:g} GPU(s) each; cluster has "
              f"{ray.cluster_resources().get('GPU', 0):g} GPU(s), {ray.cluster_resources().get('CPU', 0):g} CPU(s)")
        for (index, cell), result in wait_all(ray, refs):
            print(f"[{index + 1}/{total}] {cell.model} source={cell.source} ratio={cell.ratio:g} seed={cell.seed} "
                  f"done on {result.get('device')}")
            yield index, result
