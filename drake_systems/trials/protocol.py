"""The paper's trial protocol: the list of runs every segmenter is evaluated on.

Bacchin et al. (WasteGAN, Sec. "Robotic experiments") place ONE contaminant inside paper clutter per
run, cycling over the four contaminant classes, and add runs with paper only to measure false
positives; 58 contaminant runs and 10 paper-only runs per segmenter. Every segmenter replays the
same scenes: a run's scene seed depends only on the protocol seed and the run's index, never on the
segmenter, so two segmenters' outcomes on one run form a pair (see ``metrics.paired_comparison``).

The list is prefix-stable: asking for more runs later appends runs and keeps every earlier
run's id and seed, so a finished batch can be extended without re-running it.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

from wastegan.classes import CONTAMINANTS

PAPER_CONTAMINANT_RUNS = 58
PAPER_ONLY_RUNS = 10

# Scene seeds are readable (``wastegan sim trial --seed`` replays one): protocol seed K gives
# contaminant run i the seed K*SEED_STRIDE + i and paper-only run j the seed
# K*SEED_STRIDE + PAPER_ONLY_OFFSET + j, so the two kinds of run never share a scene.
SEED_STRIDE = 100_000
PAPER_ONLY_OFFSET = 50_000


@dataclass(frozen=True)
class RunSpec:
    """One run of the protocol: which scene to build and what the robot should find in it."""

    run_id: str  # "c000".. for contaminant runs, "p000".. for paper-only runs
    index: int  # position within its kind
    scene_seed: int
    contaminant_class: int | None  # 1..4, None for a paper-only run
    paper_only: bool

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RunSpec:
        return cls(
            run_id=str(data["run_id"]),
            index=int(data["index"]),
            scene_seed=int(data["scene_seed"]),
            contaminant_class=None if data["contaminant_class"] is None else int(data["contaminant_class"]),
            paper_only=bool(data["paper_only"]),
        )


def build_protocol(
    runs: int = PAPER_CONTAMINANT_RUNS, paper_only_runs: int = PAPER_ONLY_RUNS, seed: int = 0
) -> list[RunSpec]:
    """Contaminant runs first (classes cycling 1, 2, 3, 4, 1, ...), then the paper-only runs."""
    for name, value in (("runs", runs), ("paper_only_runs", paper_only_runs)):
        if not isinstance(value, int) or value < 0 or value >= PAPER_ONLY_OFFSET:
            raise ValueError(f"{name} must be an integer in [0, {PAPER_ONLY_OFFSET}), got {value!r}")
    if not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    base = seed * SEED_STRIDE
    spec = [
        RunSpec(f"c{i:03d}", i, base + i, CONTAMINANTS[i % len(CONTAMINANTS)], False) for i in range(runs)
    ]
    spec += [
        RunSpec(f"p{j:03d}", j, base + PAPER_ONLY_OFFSET + j, None, True) for j in range(paper_only_runs)
    ]
    return spec
