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


def test_region_scores_decide_regions_as_the_grasp_selector_does():
    """One region painted half rigid, half soft plastic is one region of the class with more probability;
    a region over background in the truth is wrong; specks under the area are not regions."""
    from wastegan.seg.calibration import region_scores

    logits = torch.full((5, 20, 20), -4.0)
    logits[0] = 4.0
    logits[1, 2:8, 2:6], logits[0, 2:8, 2:6] = 4.0, -4.0      # rigid ...
    logits[4, 2:8, 6:8], logits[0, 2:8, 6:8] = 3.0, -4.0      # ... touching soft: one region
    logits[2, 12:18, 12:18], logits[0, 12:18, 12:18] = 2.0, -4.0  # a cardboard region on background truth
    logits[3, 0, 19], logits[0, 0, 19] = 5.0, -4.0            # a one-pixel speck
    truth = torch.zeros(20, 20, dtype=torch.long)
    truth[2:8, 2:8] = 1
    scores = region_scores(logits, truth, min_area_px=4, classes=(1, 2, 3, 4))
    assert len(scores) == 2 and sorted(right for _, right in scores) == [False, True]
    rigid_score = next(score for score, right in scores if right)
    # the merged region's mean rigid probability: ~1 on its 24 rigid pixels, ~0 on its 12 soft ones
    assert rigid_score == pytest.approx(24 / 36, abs=0.01)


def test_grasp_params_take_the_operating_point_unless_set():
    from wastegan.grasp import GraspParams

    point = {"region_threshold": 0.83}
    assert GraspParams().with_operating_point(point).region_score_threshold == pytest.approx(0.83)
    assert GraspParams(region_threshold=0.6).with_operating_point(point).region_threshold == pytest.approx(0.6)
    assert GraspParams().with_operating_point(None).region_score_threshold == GraspParams().threshold
    with pytest.raises(ValueError, match="region_threshold"):
        GraspParams(region_threshold=1.5)
