"""Carry a study run across machines whose work folders do not last: pack what its finished stages made,
unpack it into a fresh WORK, and check that the re-rendered data are the ones those results were made on.

    python benchmarks/study/carry.py save    --work WORK --pack PACK [--weights GLOB ...] [--half-weights GLOB ...]
    python benchmarks/study/carry.py restore --pack PACK --work WORK
    python benchmarks/study/carry.py verify  --work WORK [--not-rendered SPLIT ...]   # reproduce.sh: after the data
    python benchmarks/study/carry.py halve   --work WORK --half-weights GLOB ... [--weights GLOB ...]
    python benchmarks/study/carry.py trim    --pack PACK      # once the results are written: the record only

A pack is a folder (small enough to commit) holding:

- every small result file of WORK (``*.json``, ``*.jsonl``, ``*.yaml``, ``*.md``, ``*.png``, ``*.csv``),
  including ``timings.jsonl``, so the report still counts every stage's seconds;
- the weights later stages read: each finished GAN's ``sampler.pt`` (its pairs are drawn again from it, bit
  for bit, and it is the file that gets shipped), and the files matching ``--weights`` (default: the first
  seed's real-only segmenter, the KID feature network), and float16 copies of the segmenter checkpoints
  matching ``--half-weights`` (the sweep cells the robot trials will need: half the bytes, and the same
  float16 weights ``write_card.py`` ships, so the robot runs what a user gets);
- ``data_manifest.json``: the SHA-256 of each rendered split (every file's name and digest).

Left out, because they are re-made or not needed once a stage is finished: the rendered data (about 0.9 s
a frame; ``verify`` refuses a WORK whose re-rendered data differ from the manifest), the synthetic sets,
training states (``checkpoint.pt``, ``last.pt``) and the other cells' checkpoints. An unfinished GAN loses
its training state, so save when no GAN is halfway (or pass ``--weights 'gan/NAME/checkpoint.pt'``).

``halve`` gives a WORK that lasted the checkpoints a restored one has: the files matching ``--half-weights``
(except those matching ``--weights``, which a pack carries whole) are replaced by their float16 copies. Run
it before robot trials in a WORK that was not restored, so their results (whose records name each
segmenter's checkpoint by content) stay valid when the run moves on from its pack.

A pack that goes into the repository's tree must stay small: ``save`` refuses one over ``--max-mb`` (50 MB
by default). Once a study's results are written (docs/RESULTS.md), ``trim`` cuts its pack down to the record
``collect_results.py report`` reads (``RECORD_KEEPS``: the JSON/JSONL/YAML/Markdown records, the report's
figures), removing every weight file and the per-trial folders, so the report is still collected from what
stays and the tree holds no run outputs.

``restore`` copies the pack into WORK, which must be the run's own WORK path (its records name the data by
it), without overwriting anything there; then the plain
``reproduce.sh`` re-renders the data, verifies them, skips the finished stages and goes on.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import re
import shutil
import sys
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path

from wastegan.atomic import copy_file, write_json
from wastegan.hashing import file_sha256

SMALL_SUFFIXES = (".json", ".jsonl", ".yaml", ".md", ".png", ".csv")
SKIP_FOLDERS = ("data", "synthetic")          # re-made: rendered frames, generated pairs
DEFAULT_WEIGHTS = ("sweep/cells/*/real/ratio_0/seed_0/best.pt",)
MAX_PACK_MB = 50.0
# What a trimmed pack keeps: the files `collect_results.py report` reads once the run's bulk_record.json is
# written (tests/test_study_collect.py checks that a trimmed work folder gives the same report)
RECORD_KEEPS = ("*.json", "*.jsonl", "*.yaml", "*.md", "*.csv", "bulk_figures/*.png", "gan/*/training.png",
                "gan/*/samples/step_*.png", "trials*/bars.png")
RECORD_DROPS = ("trials*/trials",)  # one folder per robot trial; its rows are in results.jsonl
MANIFEST = "data_manifest.json"
DRIFT_LOG = "data_drift.jsonl"  # renders accepted by verify --allow-drift


def data_manifest(work: Path) -> dict[str, dict[str, object]]:
    """Per rendered split (``data/DATASET/SPLIT``): number of files and one SHA-256 over every file's relative
    name and digest."""
    manifest = {}
    for split in sorted(p for p in (work / "data").glob("*/*") if p.is_dir()):
        files = sorted(p for p in split.rglob("*") if p.is_file())
        digest = hashlib.sha256()
        for f in files:
            digest.update(f"{f.relative_to(split)}\0{file_sha256(f)}\n".encode())
        manifest[str(split.relative_to(work))] = {"files": len(files), "sha256": digest.hexdigest()}
    return manifest


def files_to_pack(work: Path, weights: list[str]) -> list[Path]:
    small = [p for p in work.rglob("*") if p.is_file() and p.suffix in SMALL_SUFFIXES
             and p.relative_to(work).parts[0] not in SKIP_FOLDERS]
    # reproduce.sh exports a GAN's sampler file once its training has finished
    heavy = list((work / "gan").glob("*/sampler.pt"))
    heavy += matching(work, weights)
    return sorted(set(small) | set(heavy))


def matching(work: Path, patterns: Sequence[str]) -> set[Path]:
    """The files under ``work`` matching any of the glob ``patterns``."""
    return {p for pattern in patterns for p in work.glob(pattern) if p.is_file()}


def half_weight_files(work: Path, half_weights: Sequence[str], whole: set[Path]) -> list[Path]:
    """The checkpoints matching ``half_weights`` that travel as float16 copies (not those carried whole)."""
    return sorted(matching(work, half_weights) - whole)


def halve(work: Path, half_weights: Sequence[str], weights: Sequence[str]) -> None:
    from wastegan.seg.infer import read_checkpoint, write_half_precision_checkpoint

    if not half_weights:
        raise ValueError("--half-weights: give at least one glob of checkpoints to store as float16")
    whole = matching(work, weights)
    replaced = kept = 0
    for f in half_weight_files(work, half_weights, whole):
        if read_checkpoint(f).get("weights_dtype") == "float16":
            kept += 1
            continue
        write_half_precision_checkpoint(f, f)  # an atomic replace: a kill leaves the float32 file
        replaced += 1
    print(f"stored {replaced} checkpoints as float16 in {work} ({kept} were already, {len(whole)} kept whole)")


def save(work: Path, pack: Path, weights: list[str], half_weights: Sequence[str] = (),
         max_mb: float = MAX_PACK_MB) -> None:
    if not (work / "timings.jsonl").is_file():
        raise ValueError(f"--work {work}: no timings.jsonl, not a study work folder")
    manifest = data_manifest(work)
    if not manifest:
        raise ValueError(f"--work {work}: no rendered data under data/ to record")
    # a split this machine did not render (verify --not-rendered) keeps the digest the results were made on
    if (work / MANIFEST).is_file():
        carried = json.loads((work / MANIFEST).read_text())
        manifest = {**{split: v for split, v in carried.items() if split not in manifest}, **manifest}
    files = files_to_pack(work, weights)
    halves = half_weight_files(work, half_weights, set(files))
    # a float16 copy holds about half the bytes of its float32 checkpoint
    planned = (sum(f.stat().st_size for f in files) + sum(f.stat().st_size for f in halves) / 2) / 1e6
    if planned > max_mb:
        raise ValueError(f"--pack {pack}: the pack would hold about {planned:.0f} MB, over --max-mb {max_mb:g}; "
                         "carry fewer weights (--weights / --half-weights) or keep the run's bulk outside the tree")
    staging = pack.with_name(pack.name + ".partial")
    if staging.exists():
        shutil.rmtree(staging)
    for f in files:
        copy_file(f, staging / f.relative_to(work))
    if halves:
        from wastegan.seg.infer import write_half_precision_checkpoint

        for f in halves:
            (staging / f.relative_to(work)).parent.mkdir(parents=True, exist_ok=True)
            write_half_precision_checkpoint(f, staging / f.relative_to(work))
    files += halves
    write_json(staging / MANIFEST, manifest)
    if pack.exists():  # replace the old pack only once the new one is whole
        shutil.rmtree(pack)
    staging.rename(pack)
    size = sum(f.stat().st_size for f in pack.rglob("*") if f.is_file())
    print(f"packed {len(files)} files and the data manifest of {len(manifest)} splits, {size / 1e6:.1f} MB, "
          f"into {pack}")


def record_files(pack: Path) -> set[Path]:
    """The files of ``pack`` that a trimmed pack keeps (``RECORD_KEEPS`` outside ``RECORD_DROPS``)."""
    dropped = [folder for pattern in RECORD_DROPS for folder in pack.glob(pattern)]
    kept: set[Path] = set()
    for pattern in RECORD_KEEPS:  # a bare name pattern matches at any depth, a path pattern from the top
        kept |= {p for p in (pack.glob(pattern) if "/" in pattern else pack.rglob(pattern)) if p.is_file()}
    return {p for p in kept if not any(folder in p.parents for folder in dropped)}


def trim(pack: Path) -> None:
    if not (pack / MANIFEST).is_file():
        raise ValueError(f"--pack {pack}: no {MANIFEST}, not a pack written by `carry.py save`")
    if not (pack / "bulk_record.json").is_file():
        raise ValueError(f"--pack {pack}: no bulk_record.json; run `collect_results.py report` on the run's WORK "
                         "(with its data) first, so the report can be collected again without the bulk")
    keep = record_files(pack)
    removed = [p for p in pack.rglob("*") if p.is_file() and p not in keep]
    freed = sum(p.stat().st_size for p in removed)
    for p in removed:
        p.unlink()
    for folder in sorted((p for p in pack.rglob("*") if p.is_dir()), key=lambda p: len(p.parts), reverse=True):
        if not any(folder.iterdir()):
            folder.rmdir()
    left = sum(p.stat().st_size for p in keep)
    print(f"trimmed {pack}: removed {len(removed)} files ({freed / 1e6:.1f} MB), kept {len(keep)} "
          f"({left / 1e6:.1f} MB)")


def packed_work(pack: Path) -> str | None:
    """The WORK path the packed run was made in (from its study.json command), or None if unknown."""
    study = pack / "study.json"
    if not study.is_file():
        return None
    match = re.search(r"\bWORK=(\S+)", json.loads(study.read_text()).get("command", ""))
    return os.path.normpath(match.group(1)) if match else None


def restore(pack: Path, work: Path) -> None:
    if not (pack / MANIFEST).is_file():
        raise ValueError(f"--pack {pack}: no {MANIFEST}, not a pack written by `carry.py save`")
    made_in = packed_work(pack)
    if made_in is not None and made_in != os.path.normpath(work):
        raise ValueError(f"--work {work}: the packed run was made in WORK={made_in}, and its records name the data "
                         f"by that path; restore into --work {made_in} (relative to the repository root)")
    copied = kept = 0
    for f in sorted(p for p in pack.rglob("*") if p.is_file()):
        target = work / f.relative_to(pack)
        if target.exists():
            kept += 1
            continue
        copy_file(f, target)
        copied += 1
    print(f"restored {copied} files into {work} ({kept} already there, kept)")


def record_drift(work: Path, splits: dict[str, dict[str, object]]) -> None:
    """Append one line to ``DRIFT_LOG`` for this rendering (skipped when the same one is recorded already)."""
    log = work / DRIFT_LOG
    lines = [json.loads(line) for line in log.read_text().splitlines() if line.strip()] if log.is_file() else []
    if any(entry["splits"] == splits for entry in lines):
        return
    entry = {"recorded": datetime.now(UTC).isoformat(timespec="seconds"), "host": platform.node(),
             "cpu": cpu_model(), "splits": splits}
    with log.open("a") as out:  # one short line per append: a cut-off job leaves at most one partial line
        out.write(json.dumps(entry) + "\n")


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def verify(work: Path, not_rendered: Sequence[str] = (), allow_drift: bool = False) -> None:
    """Refuse a WORK whose rendered splits differ from the carried manifest. A split named in ``not_rendered``
    (one no stage left to run reads, e.g. the unlabelled frames of a GAN that has finished) may be absent;
    if it is there, it must match too.

    ``allow_drift`` accepts splits that were rendered (same file count) but differ in their bytes, as the same
    scenes rendered on another CPU can (the renderer's floating point is not bit-identical across machines),
    and records each such difference once in ``DRIFT_LOG`` so the report can say that the carried results
    were made on another machine's frames. A missing or incomplete split is refused all the same."""
    expected_path = work / MANIFEST
    if not expected_path.is_file():
        return  # not a carried run: nothing to compare with
    expected = json.loads(expected_path.read_text())
    actual = data_manifest(work)
    skipped = [split for split in expected if split in not_rendered and split not in actual]
    mismatched = [split for split, want in expected.items() if actual.get(split) != want and split not in skipped]
    differ = [f"{split} ({expected[split]['files']} files expected, {actual.get(split, {}).get('files', 0)} found)"
              for split in mismatched]
    drifted = [split for split in mismatched if actual.get(split, {}).get("files") == expected[split]["files"]]
    if mismatched and allow_drift and drifted == mismatched:
        record_drift(work, {split: {"expected": expected[split], "rendered": actual[split]} for split in drifted})
        print(f"warning: {work}: {len(drifted)} splits rendered here differ in their bytes from the carried "
              f"manifest ({', '.join(drifted)}); accepted (allow drift), recorded in {work / DRIFT_LOG}",
              file=sys.stderr)
        return
    if differ:
        raise ValueError(f"{work}: the rendered data differ from the ones the carried results were made on: "
                         f"{', '.join(differ)}. Render with the code of the run that wrote {expected_path}, "
                         f"or start a fresh WORK")
    print(f"data of {len(expected) - len(skipped)} splits match {expected_path}"
          + (f" ({', '.join(skipped)}: not rendered, no stage left needs it)" if skipped else ""))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    commands = parser.add_subparsers(dest="command", required=True)
    p = commands.add_parser("save", help="pack WORK's finished results")
    p.add_argument("--work", type=Path, required=True)
    p.add_argument("--pack", type=Path, required=True)
    p.add_argument("--weights", action="append", default=None,
                   help=f"glob under WORK of weights to carry (repeatable; default {DEFAULT_WEIGHTS[0]})")
    p.add_argument("--half-weights", action="append", default=[],
                   help="glob under WORK of segmenter checkpoints to carry as float16 copies (repeatable)")
    p.add_argument("--max-mb", type=float, default=MAX_PACK_MB,
                   help=f"refuse a pack larger than this (default {MAX_PACK_MB:g} MB: it goes into the tree)")
    p = commands.add_parser("trim", help="cut a pack down to the record the report reads (results written)")
    p.add_argument("--pack", type=Path, required=True)
    p = commands.add_parser("restore", help="unpack a pack into WORK")
    p.add_argument("--pack", type=Path, required=True)
    p.add_argument("--work", type=Path, required=True)
    p = commands.add_parser("verify", help="check WORK's rendered data against its carried manifest")
    p.add_argument("--work", type=Path, required=True)
    p.add_argument("--not-rendered", action="append", default=[], metavar="SPLIT",
                   help="a split (e.g. data/plant_unlabeled/train) that may be absent: no stage left reads it")
    p.add_argument("--allow-drift", action="store_true",
                   help=f"accept splits whose bytes differ (same file count), recording them in WORK/{DRIFT_LOG}")
    p = commands.add_parser("halve", help="store WORK's robot checkpoints as float16, as a restored run has them")
    p.add_argument("--work", type=Path, required=True)
    p.add_argument("--half-weights", action="append", default=[], help="glob under WORK (repeatable)")
    p.add_argument("--weights", action="append", default=None,
                   help=f"glob under WORK of checkpoints kept whole (repeatable; default {DEFAULT_WEIGHTS[0]})")
    args = parser.parse_args(argv)
    try:
        if args.command == "save":
            save(args.work, args.pack, args.weights or list(DEFAULT_WEIGHTS), args.half_weights, args.max_mb)
        elif args.command == "trim":
            trim(args.pack)
        elif args.command == "restore":
            restore(args.pack, args.work)
        elif args.command == "halve":
            halve(args.work, args.half_weights, args.weights or list(DEFAULT_WEIGHTS))
        else:
            verify(args.work, args.not_rendered, args.allow_drift)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
