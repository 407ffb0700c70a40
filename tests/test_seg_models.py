"""Model factory by name and local encoder weights (wastegan.seg.models)."""

import pytest
import torch

from wastegan.seg.models import (
    PAPER_MODELS,
    build_model,
    canonical_arch,
    canonical_encoder,
    load_encoder_weights,
    output_stride,
)

torch.set_num_threads(1)


def test_names_and_aliases():
    assert canonical_arch("deeplabv3plus") == "DeepLabV3Plus" and canonical_arch("unet") == "Unet"
    assert canonical_encoder("timm-mobilenetv3_large_100") == "tu-mobilenetv3_large_100"
    assert canonical_encoder("efficientnet-b0") == "efficientnet-b0"
    with pytest.raises(ValueError, match="unknown segmentation head"):
        canonical_arch("FPNN")
    with pytest.raises(ValueError, match="unknown encoder"):
        canonical_encoder("resnet51")
    with pytest.raises(ValueError, match="timm has no model"):
        canonical_encoder("tu-not_a_model")


def test_the_eight_paper_models_build_without_downloads():
    assert len(PAPER_MODELS) == 8 and len(set(PAPER_MODELS)) == 8
    for arch, encoder in PAPER_MODELS:
        model = build_model(arch, encoder, 5)
        assert model.segmentation_head[0].out_channels == 5
        assert output_stride(model) == (16 if arch == "DeepLabV3Plus" else 32)


def test_forward_shape_small_model():
    model = build_model("DeepLabV3Plus", "tu-mobilenetv3_small_050", 5).eval()
    with torch.no_grad():
        assert model(torch.zeros(1, 3, 32, 48)).shape == (1, 5, 32, 48)


def test_local_encoder_weights_file(tmp_path):
    torch.manual_seed(0)
    source = build_model("Unet", "tu-mobilenetv3_small_050", 5)
    timm_keys = tmp_path / "backbone.pth"  # keys of the bare timm backbone, plus a classifier to skip
    torch.save({**source.encoder.model.state_dict(), "classifier.weight": torch.zeros(10, 4)}, timm_keys)
    torch.manual_seed(1)
    target = build_model("Unet", "tu-mobilenetv3_small_050", 5, encoder_weights=timm_keys)
    for k, v in source.encoder.state_dict().items():
        assert torch.equal(v, target.encoder.state_dict()[k]), k
    smp_keys = tmp_path / "model.pt"  # a whole smp model state dict nested under "state_dict"
    torch.save({"state_dict": source.state_dict()}, smp_keys)
    counts = load_encoder_weights(build_model("Unet", "tu-mobilenetv3_small_050", 5), smp_keys)
    assert counts["loaded"] == len(source.encoder.state_dict()) and counts["missing"] == 0


def test_bad_encoder_weights_files(tmp_path):
    model = build_model("Unet", "tu-mobilenetv3_small_050", 5)
    with pytest.raises(FileNotFoundError, match="encoder weights file not found"):
        load_encoder_weights(model, tmp_path / "nope.pth")
    garbage = tmp_path / "garbage.pth"
    garbage.write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="not a readable"):
        load_encoder_weights(model, garbage)
    unrelated = tmp_path / "unrelated.pth"
    torch.save({"foo.weight": torch.zeros(3)}, unrelated)
    with pytest.raises(ValueError, match="no parameter matches"):
        load_encoder_weights(model, unrelated)


def test_head_options_set_decoder_widths_and_refuse_what_a_head_lacks():
    from wastegan.seg.models import head_options

    assert head_options("Unet") == {} and head_options("deeplabv3plus", None, None) == {}
    unet = build_model("Unet", "tu-mobilenetv3_small_050", 5,
                       options=head_options("Unet", decoder_channels=(32, 16, 16, 8, 8)))
    assert unet.segmentation_head[0].in_channels == 8
    deeplab = build_model("DeepLabV3Plus", "tu-mobilenetv3_small_050", 5,
                          options=head_options("DeepLabV3Plus", atrous_rates=(1, 2, 3), decoder_channels=64))
    assert deeplab.segmentation_head[0].in_channels == 64
    with torch.no_grad():
        assert unet.eval()(torch.zeros(1, 3, 32, 64)).shape == deeplab.eval()(torch.zeros(1, 3, 32, 64)).shape
    with pytest.raises(ValueError, match="five widths"):
        head_options("Unet", decoder_channels=64)
    with pytest.raises(ValueError, match="one width"):
        head_options("DeepLabV3Plus", decoder_channels=(64, 32))
    with pytest.raises(ValueError, match="DeepLabV3Plus only"):
        head_options("Unet", atrous_rates=(1, 2, 3))
