"""--device: auto falls back to the CPU and says so, cuda without CUDA is a clear error (exit 2) in every
command, --amp is refused on the CPU, and an explicit --device cpu gives the same bits as before."""

import pytest
import torch
from conftest import make_toy_dataset
from typer.testing import CliRunner

from wastegan.device import DeviceError, check_amp, device_note, resolve_device
from wastegan_cli.main import app

torch.set_num_threads(1)
no_cuda = pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has CUDA")


@no_cuda
def test_auto_falls_back_to_the_cpu_and_says_so():
    assert resolve_device("auto") == torch.device("cpu") == resolve_device(None)
    note = device_note("auto", resolve_device("auto"))
    assert note.startswith("device: cpu (auto:") and "no CUDA device" in note
    assert resolve_device("cpu") == torch.device("cpu") and device_note("cpu", torch.device("cpu")) == "device: cpu"


@no_cuda
@pytest.mark.parametrize("spec", ["cuda", "cuda:0", "CUDA:1"])
def test_cuda_without_cuda_is_refused(spec):
    with pytest.raises(DeviceError, match=r"CUDA is not available on this machine.*--device cpu"):
        resolve_device(spec)


@pytest.mark.parametrize("spec", ["gpu", "cpu:1", "cuda:x", "auto:0", "mps"])
def test_bad_device_names(spec):
    with pytest.raises(DeviceError, match="auto, cpu, cuda or cuda:N"):
        resolve_device(spec)


def test_cuda_indices_and_torchrun_ranks(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 2)
    monkeypatch.delenv("LOCAL_RANK", raising=False)
    assert resolve_device("auto") == torch.device("cuda", 0) == resolve_device("cuda")
    assert resolve_device("cuda:1") == torch.device("cuda", 1)
    with pytest.raises(DeviceError, match="has 2 CUDA device"):
        resolve_device("cuda:2")
    monkeypatch.setenv("LOCAL_RANK", "1")
    monkeypatch.setenv("WORLD_SIZE", "2")
    assert resolve_device("cuda") == torch.device("cuda", 1) == resolve_device("auto")
    with pytest.raises(DeviceError, match="every process would take GPU 0"):
        resolve_device("cuda:0")
    monkeypatch.setenv("LOCAL_RANK", "2")
    with pytest.raises(DeviceError, match="nproc_per_node 2"):
        resolve_device("cuda")


def test_amp_is_cuda_only():
    check_amp(False, torch.device("cpu"))
    with pytest.raises(DeviceError, match=r"--amp .*needs a CUDA device"):
        check_amp(True, torch.device("cpu"))


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    return make_toy_dataset(tmp_path_factory.mktemp("toy") / "data")


@no_cuda
def test_every_command_refuses_cuda_with_an_error_line(toy, tmp_path):
    runner = CliRunner()
    ckpt = tmp_path / "missing.pt"
    commands = [
        ["gan", "train", "--data", str(toy), "--preset", "tiny", "--steps", "1", "--out", str(tmp_path / "g")],
        ["gan", "generate", "--checkpoint", str(ckpt), "--n", "1", "--out", str(tmp_path / "s")],
        ["seg", "train", "--real", str(toy), "--preset", "tiny", "--out", str(tmp_path / "r")],
        ["seg", "eval", "--checkpoint", str(ckpt), "--data", str(toy)],
        ["seg", "sweep", "--real", str(toy), "--ratios", "0", "--preset", "tiny", "--out", str(tmp_path / "w")],
    ]
    for args in commands:
        result = runner.invoke(app, args + ["--device", "cuda"])
        assert result.exit_code == 2, (args, result.output)
        assert "error: --device cuda: CUDA is not available" in result.output, result.output
    for args in (commands[0], commands[2]):
        result = runner.invoke(app, args + ["--amp"])
        assert result.exit_code == 2 and "error: --amp" in result.output, result.output
    assert not any(p.exists() for p in (tmp_path / "g", tmp_path / "r", tmp_path / "w"))


@no_cuda
def test_gan_auto_runs_on_the_cpu_bit_for_bit_like_cpu(toy, tmp_path):
    from wastegan.gan.train import load_checkpoint

    runner = CliRunner()
    base = ["gan", "train", "--data", str(toy), "--preset", "tiny", "--steps", "2", "--seed", "4"]
    auto = runner.invoke(app, base + ["--out", str(tmp_path / "auto")])
    assert auto.exit_code == 0, auto.output
    assert "device: cpu (auto: no CUDA device" in auto.output
    cpu = runner.invoke(app, base + ["--out", str(tmp_path / "cpu"), "--device", "cpu"])
    assert cpu.exit_code == 0, cpu.output
    a, b = load_checkpoint(tmp_path / "auto" / "checkpoint.pt"), load_checkpoint(tmp_path / "cpu" / "checkpoint.pt")
    assert a["device"] == "cpu" and a["world_size"] == 1
    for key in ("generator", "generator_ema", "d_rgb", "d_seg"):
        assert all(torch.equal(a[key][k], b[key][k]) for k in a[key]), key
    gen = runner.invoke(app, ["gan", "generate", "--checkpoint", str(tmp_path / "cpu" / "checkpoint.pt"), "--n", "2",
                              "--out", str(tmp_path / "set"), "--device", "auto"])
    assert gen.exit_code == 0 and "device: cpu (auto" in gen.output, gen.output


def test_segmenter_moves_between_devices_and_the_cell_system_takes_a_device(tmp_path):
    from wastegan.seg.infer import Segmenter, make_checkpoint
    from wastegan.seg.models import build_model

    model = build_model("Unet", "tu-mobilenetv3_small_050", 5)
    path = tmp_path / "seg.pt"
    torch.save(make_checkpoint(model.state_dict(), arch="Unet", encoder="tu-mobilenetv3_small_050",
                               classes=["a", "b", "c", "d", "e"], scale=32, crop=32, output_stride=32), path)
    seg = Segmenter.load(path, "auto" if not torch.cuda.is_available() else "cpu")
    assert seg.device == torch.device("cpu") and seg.to("cpu") is seg
    pytest.importorskip("pydrake")
    from drake_systems.cell_config import SortingCellConfig
    from drake_systems.perception import LearnedSegmenterSystem

    assert SortingCellConfig().segmenter_device == "cpu"
    assert LearnedSegmenterSystem(seg, 32, 24, device="cpu")._segmenter.device == torch.device("cpu")
    if not torch.cuda.is_available():
        with pytest.raises(DeviceError, match="CUDA is not available"):
            LearnedSegmenterSystem(seg, 32, 24, device="cuda")
