"""Independent runs as Ray tasks with a GPU request: the helpers every kind of run shares, and GAN runs
(the cells of a segmenter sweep use the same helpers from ``wastegan.seg.sweep``).

Each task asks for ``num_gpus`` GPUs (a fraction shares one; 0 runs on CPUs) and one CPU; Ray places the
tasks on the GPUs of the machine, or of the cluster at ``address``, and gives each its GPUs through
CUDA_VISIBLE_DEVICES, so a task's ``device="auto"`` is its own GPU. Tasks run with one torch thread and
write their run folders themselves: on a cluster the output folders must be on a file system every
node shares. Ray is optional (``pip install 'wastegan[ray]'``); nothing here imports it until used.

    runs = [GanRun(out="runs/wastegan", data="data/plant", preset="wastegan", steps=160_000), ...]
    train_gan_runs(runs, gpus_per_run=1)               # every run at once on the GPUs Ray has
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

WORKER_ENV = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}


def import_ray():
    try:
        import ray
    except ImportError:
        raise ValueError("the ray executor needs Ray: pip install 'wastegan[ray]'") from None
    return ray


@contextlib.contextmanager
def ray_session(address: str | None = None) -> Iterator[Any]:
    """Ray, initialised here (and shut down after) unless this process already is connected."""
    ray = import_ray()
    owns = not ray.is_initialized()
    if owns:
        # the workers import this package from where the driver does (a checkout that is not installed, too)
        here = str(Path(__file__).resolve().parent.parent)
        env = {**WORKER_ENV, "PYTHONPATH": os.pathsep.join(p for p in (here, os.environ.get("PYTHONPATH")) if p)}
        ray.init(address=address, include_dashboard=False, log_to_driver=False, runtime_env={"env_vars": env})
    try:
        yield ray
    finally:
        if owns:
            ray.shutdown()


def one_thread() -> None:
    import torch

    torch.set_num_threads(1)


def check_gpus(ray, per_task: float, option: str) -> None:
    """A task asking for more GPUs than the cluster has would wait forever: say so instead."""
    have = float(ray.cluster_resources().get("GPU", 0))
    if per_task > have:
        raise ValueError(f"{option} {per_task:g}: the Ray cluster has {have:g} GPU(s), so no task could start; "
                         f"use {option} 0 to run on CPUs")


def wait_all(ray, refs: dict[Any, Any]) -> Iterator[tuple[Any, Any]]:
    """(key, result) as the tasks finish; a failed task cancels the others and raises its error."""
    pending = list(refs)
    try:
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            for ref in ready:
                yield refs[ref], ray.get(ref)
    finally:
        for ref in pending:
            ray.cancel(ref, force=True)


# --- sweep cells ------------------------------------------------------------------------------------


# --- GAN runs ---------------------------------------------------------------------------------------


@dataclasses.dataclass
class GanRun:
    """One ``wastegan gan train`` run: continued from OUT/checkpoint.pt when there is one."""

    out: str
    data: str
    steps: int
    preset: str = "wastegan"
    seed: int = 0
    unlabeled: str | None = None
    kid_features: str | None = None
    overrides: dict[str, dict[str, Any]] = dataclasses.field(default_factory=dict)  # e.g. {"train": {...}}


@dataclasses.dataclass
class GanPlan:
    """A ``gan train-many`` plan file: ``runs:``, a list of ``GanRun`` mappings."""

    runs: list[GanRun] = dataclasses.field(default_factory=list)


def load_plan(path: str | os.PathLike) -> GanPlan:
    """A plan YAML, typed (wastegan.config) and checked before any run starts: at least one run, steps >= 1,
    every run's preset and overrides valid. Errors name the file and the run."""
    from wastegan.config import load_yaml, named_in
    from wastegan.gan.config import load_preset

    plan = load_yaml(GanPlan, path)
    if not plan.runs:
        raise ValueError(f"{path}: expected `runs:` with a list of runs")
    for i, run in enumerate(plan.runs):
        if run.steps < 1:
            raise ValueError(f"{path}: runs.{i}.steps must be >= 1, got {run.steps}")
        named_in(f"{path}: runs.{i}", lambda run=run: load_preset(run.preset, run.overrides))
    return plan


def train_gan_run(run: GanRun | dict, device: str = "auto", amp: bool = False, progress: bool = True) -> dict:
    """Train (or continue) one GAN run on ``device``; returns its summary.json content."""
    from wastegan.config import to_dict
    from wastegan.gan.config import load_preset
    from wastegan.gan.train import CHECKPOINT_NAME, GanTrainer

    run = run if isinstance(run, GanRun) else GanRun(**run)
    cfg = load_preset(run.preset, run.overrides)
    if (Path(run.out) / CHECKPOINT_NAME).is_file():
        trainer = GanTrainer.resume(run.out, run.data, run.unlabeled, progress=progress, device=device, amp=amp)
        if to_dict(trainer.cfg) != to_dict(cfg):
            raise ValueError(f"{Path(run.out) / CHECKPOINT_NAME}: its config differs from the run's "
                             f"({run.preset} with {run.overrides}); use another out")
    else:
        trainer = GanTrainer(cfg, run.data, run.out, run.seed, run.unlabeled, progress, run.kid_features,
                             device=device, amp=amp)
    return trainer.train(run.steps)


def _gan_task(run: dict, device: str, amp: bool) -> dict:
    one_thread()
    return train_gan_run(run, device, amp, progress=False)


def train_gan_runs(runs: list[GanRun | dict], executor: str = "ray", gpus_per_run: float = 1.0,
                   address: str | None = None, device: str = "auto", amp: bool = False) -> list[dict]:
    """Train every run: one after another (``executor="local"``) or as Ray tasks with ``gpus_per_run`` GPUs
    each; returns their summaries in the order of ``runs``."""
    runs = [r if isinstance(r, GanRun) else GanRun(**r) for r in runs]
    outs = [str(Path(r.out).resolve()) for r in runs]
    if len(set(outs)) != len(outs):
        raise ValueError("two GAN runs share an out folder")
    if executor == "local":
        if address is not None:
            raise ValueError("--address only applies to --executor ray")
        return [train_gan_run(r, device, amp) for r in runs]
    if executor != "ray":
        raise ValueError(f"executor must be 'local' or 'ray', got {executor!r}")
    if not gpus_per_run >= 0:
        raise ValueError(f"gpus_per_run must be >= 0, got {gpus_per_run}")
    with ray_session(address) as ray:
        check_gpus(ray, gpus_per_run, "--gpus-per-run")
        task = ray.remote(num_gpus=gpus_per_run, num_cpus=1, max_retries=0)(_gan_task)
        refs = {task.remote(dataclasses.asdict(r), device, amp): i for i, r in enumerate(runs)}
        summaries: dict[int, dict] = {}
        for i, summary in wait_all(ray, refs):
            print(f"gan run {runs[i].out}: {summary['steps']} steps on {summary.get('device')}")
            summaries[i] = summary
    return [summaries[i] for i in range(len(runs))]
