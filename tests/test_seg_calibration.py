"""Temperature scaling and the expected calibration error (wastegan.seg.calibration)."""

import pytest
import torch

from wastegan.seg.calibration import CalibrationStats, fit_temperature, fit_temperature_to_logits

torch.set_num_threads(1)


def _ece(logits, targets, temperature=1.0):
    """ECE of (N, C) logits: as one (C, N, 1) 'frame'."""
    stats = CalibrationStats()
    stats.update(torch.softmax(logits / temperature, 1).T[:, :, None], targets[:, None])
    return stats.ece()


def test_fit_recovers_a_known_temperature_and_lowers_the_ece():
    gen = torch.Generator().manual_seed(0)
    true_logits = 1.5 * torch.randn(20_000, 5, generator=gen)
    targets = torch.multinomial(torch.softmax(true_logits, 1), 1, generator=gen)[:, 0]  # calibrated by design
    overconfident = 3.0 * true_logits
    t = fit_temperature_to_logits(overconfident, targets)
    assert t == pytest.approx(3.0, rel=0.05)
    before, after = _ece(overconfident, targets), _ece(overconfident, targets, t)
    assert after < 0.02 < before and after < before / 4
    # scaling changes no prediction
    assert torch.equal((overconfident / t).argmax(1), overconfident.argmax(1))
    # an underconfident model gets T < 1
    assert fit_temperature_to_logits(true_logits / 2.0, targets) == pytest.approx(0.5, rel=0.05)


def test_ece_of_known_histograms_and_ignored_pixels():
    # every pixel predicted class 0 with probability 0.9: 60 % right -> ECE |0.6 - 0.9| = 0.3
    probs = torch.tensor([0.9, 0.05, 0.05])[:, None, None].expand(3, 2, 5).clone()
    target = torch.tensor([[0, 0, 0, 1, 2], [0, 0, 0, 1, 2]])
    stats = CalibrationStats()
    stats.update(probs, target)
    assert stats.ece() == pytest.approx(0.3)
    summary = stats.summary()
    assert summary["pixels"] == 10 and summary["bins"] == 15 and len(summary["reliability"]) == 15
    (used,) = [b for b in summary["reliability"] if b["pixels"]]
    assert used["bin_low"] <= 0.9 < used["bin_high"]
    assert (used["confidence"], used["accuracy"]) == (pytest.approx(0.9), pytest.approx(0.6))
    # ignored pixels (255) count nowhere; a perfectly confident, right prediction has ECE 0
    sure = torch.zeros(3, 1, 2)
    sure[0] = 1.0
    perfect = CalibrationStats()
    perfect.update(sure, torch.tensor([[0, 255]]))
    assert perfect.ece() == pytest.approx(0.0) and perfect.summary()["pixels"] == 1
    assert CalibrationStats().ece() is None


class _ScaledConv(torch.nn.Module):
    """A 'segmenter' whose logits are a fixed, overconfident function of the (normalised) image."""

    def __init__(self, weight):
        super().__init__()
        self.conv = torch.nn.Conv2d(3, 3, 1, bias=False)
        with torch.no_grad():
            self.conv.weight.copy_(weight)

    def forward(self, x):
        return self.conv(x)


def test_fit_temperature_on_a_dataset_reports_before_and_after():
    gen = torch.Generator().manual_seed(1)
    items = []
    model = _ScaledConv(4.0 * torch.randn(3, 3, 1, 1, generator=gen))
    for _ in range(3):
        image = torch.rand(3, 8, 8, generator=gen)
        mask = torch.randint(0, 3, (8, 8), generator=gen)
        mask[0, 0] = 255
        items.append({"image": image, "mask": mask})
    result = fit_temperature(model, items, stride=1)
    assert result["temperature"] > 0 and result["pixels"] == 3 * 63 and result["fitted_on"] == "val"
    assert result["nll_after"] <= result["nll_before"] + 1e-9
    assert 0 <= result["ece_after"] <= 1 and 0 <= result["ece_before"] <= 1
    assert model.training  # the model's mode is restored
