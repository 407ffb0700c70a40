"""Data-parallel training under torchrun on the CPU (gloo, 2 processes, tiny presets).

- GAN: 2 processes x batch 4 equal 1 process x batch 8, up to float rounding, when every loss term is a
  mean over samples (L_p, L_s, L_imc and L_share are computed per rank, style mixing and DiffAugment draw
  from each rank's own stream: with them on the runs differ by design, see wastegan/gan/train.py);
- GAN: a 2-process run resumed from its checkpoint ends bit-for-bit where the uninterrupted one ends, and a
  resume with another number of processes is refused;
- segmenter: the same for DDP, and the sharded sampler gives every patch to exactly one rank per epoch.
"""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from conftest import make_toy_dataset
from typer.testing import CliRunner

from wastegan.config import save_yaml
from wastegan.distributed import ShardedBatchSampler
from wastegan.gan.config import load_preset
from wastegan.gan.train import GanTrainer, load_checkpoint
from wastegan_cli.main import app

torch.set_num_threads(1)
ROOT = Path(__file__).resolve().parent.parent
TORCHRUN = shutil.which("torchrun", path=os.pathsep.join([str(Path(sys.executable).parent), os.environ["PATH"]]))
pytestmark = pytest.mark.skipif(TORCHRUN is None or not torch.distributed.is_available()
                                or not torch.distributed.is_gloo_available(), reason="needs torchrun and gloo")
# Float rounding of the gradient all-reduce (the mean of 2 half-batch means vs one mean of 8) after 3 Adam
# steps: measured 1e-5 to 1.4e-4 relative (L2) on the parameters' displacement from their initial values, and
# 5e-7 on the losses; with every term of the tiny preset on (per-rank L_p / L_s / L_imc, rank-stream style
# mixing) the displacements differ by 60-110 %, so these bounds tell a true equivalence from a near one.
DISPLACEMENT_RTOL = 1e-2
LOSS_RTOL = 1e-4


def torchrun(*args, nproc=2, check=True):
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": os.pathsep.join([str(ROOT), str(ROOT / "tests")])}
    env.pop("RANK", None), env.pop("WORLD_SIZE", None), env.pop("LOCAL_RANK", None)
    result = subprocess.run([TORCHRUN, "--standalone", "--nproc_per_node", str(nproc), *map(str, args)], env=env,
                            capture_output=True, text=True, timeout=600, cwd=ROOT)
    if check:
        assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-6000:]
    return result


def gan_cli(data, preset, out, steps, *extra):
    return ["-m", "wastegan_cli", "gan", "train", "--data", data, "--preset", preset, "--out", out, "--steps", steps,
            "--device", "cpu", "--threads", "1", *extra]


@pytest.fixture(scope="module")
def shapes(tmp_path_factory):
    return make_toy_dataset(tmp_path_factory.mktemp("shapes") / "data", splits=(("train", 7),))


def displacement_difference(a: dict, b: dict, init: dict) -> float:
    """||(a - init) - (b - init)|| / ||b - init|| over the floating tensors of two state dicts."""
    keys = [k for k in init if init[k].is_floating_point()]
    num = sum(float(((a[k].double() - b[k].double()) ** 2).sum()) for k in keys)
    den = sum(float(((b[k].double() - init[k].double()) ** 2).sum()) for k in keys)
    return (num / den) ** 0.5


def test_gan_two_processes_equal_one_process_with_the_global_batch(shapes, tmp_path):
    cfg = load_preset("tiny", {"model": {"style_mixing_prob": 0.0},
                               "loss": {"perceptual_weight": 0.0, "sharpness_weight": 0.0, "imc_weight": 0.0},
                               "train": {"log_every": 1}})
    preset = tmp_path / "separable.yaml"
    save_yaml(cfg, preset)
    torchrun(*gan_cli(shapes, preset, tmp_path / "ddp", 3, "--batch-size", "4"))
    single = CliRunner().invoke(app, gan_cli(shapes, preset, tmp_path / "one", 3, "--batch-size", "8")[2:])
    assert single.exit_code == 0, single.output
    ddp, one = load_checkpoint(tmp_path / "ddp" / "checkpoint.pt"), load_checkpoint(tmp_path / "one" / "checkpoint.pt")
    assert ddp["world_size"] == 2 and len(ddp["ranks"]) == 2 and one["world_size"] == 1
    start = GanTrainer(cfg, shapes, tmp_path / "init", seed=0, progress=False)  # both runs' initial weights
    for key, module in (("generator", start.g), ("d_rgb", start.d_rgb), ("d_seg", start.d_seg)):
        assert displacement_difference(ddp[key], one[key], module.state_dict()) < DISPLACEMENT_RTOL, key
    assert [h["step"] for h in ddp["history"]] == [1, 2, 3]
    for h_ddp, h_one in zip(ddp["history"], one["history"]):
        for k, v in h_one.items():
            assert h_ddp[k] == pytest.approx(v, rel=LOSS_RTOL, abs=1e-6), (h_one["step"], k)
    # the same real patches and latents: the first step's D scores of the real batch agree before any update
    assert ddp["history"][0]["D_rgb_real"] == pytest.approx(one["history"][0]["D_rgb_real"], rel=1e-5)


def test_gan_under_torchrun_resumes_exactly_and_refuses_another_world_size(shapes, tmp_path):
    # every term on: style mixing and DiffAugment from the rank streams, lazy R1, L_imc / L_share per rank
    cfg = load_preset("tiny", {"loss": {"diffaugment": "color,translation,cutout", "r1_gamma": 1.0, "r1_every": 2,
                                        "collapse_guard": True}, "train": {"metrics_every": 2, "batch_size": 2}})
    preset = tmp_path / "full.yaml"
    save_yaml(cfg, preset)
    torchrun(*gan_cli(shapes, preset, tmp_path / "straight", 4))
    torchrun(*gan_cli(shapes, preset, tmp_path / "resumed", 2))
    torchrun(*gan_cli(shapes, preset, tmp_path / "resumed", 4, "--resume"))
    a = load_checkpoint(tmp_path / "straight" / "checkpoint.pt")
    b = load_checkpoint(tmp_path / "resumed" / "checkpoint.pt")
    assert a["step"] == b["step"] == 4 and a["history"][-1] == b["history"][-1]  # (the first run logged its end)
    for key in ("generator", "generator_ema", "d_rgb", "d_seg"):
        assert all(torch.equal(a[key][k], b[key][k]) for k in a[key]), key
    for r in range(2):
        assert torch.equal(a["ranks"][r]["rng"]["cpu"], b["ranks"][r]["rng"]["cpu"])
        assert torch.equal(a["ranks"][r]["imc"]["fake_joint"], b["ranks"][r]["imc"]["fake_joint"])
    assert not torch.equal(a["ranks"][0]["imc"]["fake_joint"], a["ranks"][1]["imc"]["fake_joint"])  # per rank
    # rank 0 alone wrote: one metrics line per measurement, the sample grids, the summary
    lines = (tmp_path / "straight" / "metrics.jsonl").read_text().splitlines()
    assert len(lines) == 2 and (tmp_path / "straight" / "samples" / "step_0000004.png").is_file()
    refused = CliRunner().invoke(app, gan_cli(shapes, preset, tmp_path / "straight", 5, "--resume")[2:])
    assert refused.exit_code == 2 and "trained by 2 process(es), resumed by 1" in refused.output, refused.output


def test_sharded_batches_cover_every_item_once_per_epoch():
    def sampler():  # every rank's loader generator is seeded alike
        return torch.utils.data.RandomSampler(range(11), generator=torch.Generator().manual_seed(0))

    shards = [list(ShardedBatchSampler(sampler(), 6, False, r, 2)) for r in range(2)]
    whole = list(torch.utils.data.BatchSampler(sampler(), 6, False))
    assert [len(b) for b in shards[0]] == [3, 3] and [len(b) for b in shards[1]] == [3, 2]
    for batch, s0, s1 in zip(whole, *shards):
        assert sorted(s0 + s1) == sorted(batch) and not set(s0) & set(s1)


def test_segmenter_under_torchrun_resumes_exactly(tmp_path):
    from wastegan.seg.toy import write_toy_dataset

    real = write_toy_dataset(tmp_path / "real", {"train": 12, "val": 2})
    out = tmp_path / "straight"
    torchrun("-m", "wastegan_cli", "seg", "train", "--real", real, "--preset", "tiny", "--epochs", "2",
             "--batch-size", "4", "--out", out, "--device", "cpu", "--threads", "1")
    torchrun(ROOT / "tests" / "ddp_seg_worker.py", real, tmp_path / "resumed", 2)
    a = torch.load(out / "last.pt", weights_only=True)
    b = torch.load(tmp_path / "resumed" / "last.pt", weights_only=True)
    assert a["epoch"] == b["epoch"] == 2 and a["world_size"] == 2
    assert all(torch.equal(a["model"][k], b["model"][k]) for k in a["model"])
    assert not torch.equal(a["rank_torch_rng"][0], a["rank_torch_rng"][1])  # each rank its own crops
    summary = __import__("json").loads((out / "summary.json").read_text())
    assert summary["world_size"] == 2 and summary["batch_per_rank"] == 4 and (out / "best.pt").is_file()
