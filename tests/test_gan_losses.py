"""Unit tests of the WasteGAN losses and the slog output activation."""

import math

import pytest
import torch

from wastegan.gan.discriminator import slog
from wastegan.gan.losses import (
    ImageLabelCorrelationLoss,
    cadv_loss,
    imc_distance,
    sharpness_loss,
    soft_joint_histogram,
    unbalanced_hinge,
)
from wastegan.gan.real_data import one_hot_mask

torch.set_num_threads(1)  # the tests share 2 cores with others; one thread avoids OpenMP spin contention


def test_slog_values_oddness_and_positive_gradient_everywhere():
    x = torch.tensor([-100.0, -3.0, -0.5, 0.0, 0.5, 3.0, 100.0], dtype=torch.float64, requires_grad=True)
    y = slog(x, a=2.0)
    expected = torch.sign(x.detach()) * torch.log1p(2.0 * x.detach().abs())
    assert torch.allclose(y, expected)
    assert y[4].item() == pytest.approx(math.log(2.0))  # slog(0.5) = log(1 + 2 * 0.5)
    assert torch.allclose(slog(-x.detach(), 2.0), -slog(x.detach(), 2.0))  # odd
    y.sum().backward()
    assert torch.all(x.grad > 0)
    assert x.grad[3].item() == pytest.approx(2.0)  # slog'(0) = a, also exactly at zero
    assert torch.allclose(x.grad, 2.0 / (1.0 + 2.0 * x.detach().abs()))
    dense = torch.linspace(-50, 50, 10001, requires_grad=True)
    slog(dense, 0.7).sum().backward()
    assert torch.all(dense.grad > 0)


def test_slog_rejects_a_boolean_or_non_positive_a():
    for bad in (True, False, 0.0, -1.0):
        with pytest.raises(ValueError, match="positive real"):
            slog(torch.zeros(2), bad)


def test_cadv_optimum_is_at_plus_minus_k():
    k = 0.5
    scores = torch.linspace(-2, 2, 401)
    real_terms = torch.stack([cadv_loss(s.view(1), torch.tensor([-k]), k)[0] for s in scores])
    fake_terms = torch.stack([cadv_loss(torch.tensor([k]), s.view(1), k)[1] for s in scores])
    # The real term is zero exactly for D(x_R) >= k, the fake term for D(x_G) <= -k.
    assert torch.all(real_terms[scores >= k] == 0) and torch.all(real_terms[scores < k - 1e-6] > 0)
    assert torch.all(fake_terms[scores <= -k] == 0) and torch.all(fake_terms[scores > -k + 1e-6] > 0)
    real_term, fake_term = cadv_loss(torch.full((4,), k), torch.full((4,), -k), k)
    assert real_term.item() == 0 and fake_term.item() == 0
    real_term, fake_term = cadv_loss(torch.zeros(4), torch.zeros(4), k)
    assert real_term.item() == pytest.approx(k) and fake_term.item() == pytest.approx(k)


def test_unbalanced_hinge_signs_and_weights():
    fake = torch.tensor([1.0, 3.0], requires_grad=True)
    real = torch.tensor([2.0, 2.0])
    loss = unbalanced_hinge(fake, real, alpha=0.8)
    assert loss.item() == pytest.approx(-0.8 * 2.0 + 0.2 * 2.0)
    loss.backward()
    assert torch.all(fake.grad < 0)  # G lowers the loss by raising D(x_G)
    assert torch.allclose(fake.grad, torch.full((2,), -0.8 / 2))
    assert unbalanced_hinge(torch.zeros(2), torch.ones(2), alpha=0.8).item() == pytest.approx(0.2)
    assert unbalanced_hinge(torch.ones(2), torch.zeros(2), alpha=1.0).item() == pytest.approx(-1.0)


def _random_pair(seed: int, b: int = 2, c: int = 5, s: int = 16):
    g = torch.Generator().manual_seed(seed)
    images = torch.rand(b, 3, s, s, generator=g)
    masks = torch.randint(0, c, (b, s, s), generator=g)
    return images, one_hot_mask(masks, c)


def test_soft_histogram_is_a_normalised_joint_distribution():
    images, onehot = _random_pair(0)
    joint = soft_joint_histogram(images, onehot, bins=8)
    assert joint.shape == (3, 5, 8)
    assert torch.allclose(joint.sum(dim=(1, 2)), torch.ones(3))
    assert torch.all(joint >= 0)
    # A pixel exactly on bin centre j puts all its mass in bin j.
    single = soft_joint_histogram(torch.full((1, 3, 1, 1), 3 / 7), one_hot_mask(torch.tensor([[[2]]]), 5), bins=8)
    assert single[:, 2, 3].tolist() == pytest.approx([1.0, 1.0, 1.0])


def test_imc_is_zero_for_identical_and_positive_for_different_distributions():
    images, onehot = _random_pair(1)
    joint = soft_joint_histogram(images, onehot, bins=16)
    assert imc_distance(joint, joint).item() == pytest.approx(0.0, abs=1e-7)
    loss = ImageLabelCorrelationLoss(5, bins=16, ema=0.9)
    assert loss(images, onehot, images, onehot).item() == pytest.approx(0.0, abs=1e-7)
    assert loss(images, onehot, images, onehot).item() == pytest.approx(0.0, abs=1e-7)  # EMA of equal stats
    other = ImageLabelCorrelationLoss(5, bins=16, ema=0.9)
    assert other(images.pow(3), onehot, images, onehot).item() > 0.1  # darker generated pixels
    # Same pixels, classes reassigned to other pixels: per-class distributions differ.
    shuffled = onehot[:, :, torch.randperm(16)]
    assert ImageLabelCorrelationLoss(5, bins=16)(images, shuffled, images, onehot).item() > 0.05


def test_imc_ignores_pixels_marked_255_and_absent_classes():
    images, _ = _random_pair(2)
    masks = torch.zeros(2, 16, 16, dtype=torch.long)
    masks[:, :8] = 1
    masks[:, :2] = 255
    onehot = one_hot_mask(masks, 5)
    assert torch.all(onehot[:, :, :2] == 0)
    joint = soft_joint_histogram(images, onehot, bins=8)
    assert torch.allclose(joint.sum(dim=(1, 2)), torch.ones(3))
    assert torch.all(joint[:, 2:] == 0)  # classes 2..4 absent
    fake_probs = torch.softmax(torch.randn(2, 5, 16, 16), 1)
    value = imc_distance(joint, soft_joint_histogram(images, fake_probs, bins=8))
    assert torch.isfinite(value) and value > 0


def test_imc_gradient_reaches_generator_image_and_mask_outputs():
    from wastegan.gan.generator import Generator

    torch.manual_seed(0)
    g = Generator(resolution=16, d_latent=16, mapping_layers=2, num_classes=5, layers_per_block=3,
                  channel_base=128, channel_max=16)
    real_images, real_onehot = _random_pair(3, b=2, s=16)
    loss = ImageLabelCorrelationLoss(5, bins=16, ema=0.9)
    for step in range(2):  # the second call exercises the EMA with a detached history
        rgb, logits = g(torch.randn(2, 16))
        rgb.retain_grad()
        logits.retain_grad()
        g.zero_grad()
        value = loss((rgb + 1) / 2, torch.softmax(logits, 1), real_images, real_onehot)
        value.backward()
        assert value.item() > 0
        assert rgb.grad is not None and rgb.grad.abs().sum() > 0, f"no gradient to the image at call {step}"
        assert logits.grad is not None and logits.grad.abs().sum() > 0, f"no gradient to the mask at call {step}"
        synth_grads = [p.grad for p in g.synthesis.parameters() if p.grad is not None]
        assert synth_grads and sum(gr.abs().sum() for gr in synth_grads) > 0
    state = loss.state_dict()
    assert not state["fake_joint"].requires_grad and state["fake_joint"].shape == (3, 5, 16)


def test_sharpness_loss_zero_for_same_image_and_penalises_blur():
    images, _ = _random_pair(4)
    assert sharpness_loss(images, images).item() == pytest.approx(0.0, abs=1e-6)
    blurred = torch.nn.functional.avg_pool2d(images, 3, 1, 1).requires_grad_(True)
    value = sharpness_loss(blurred, images)
    assert value.item() > 0.05
    value.backward()
    assert blurred.grad.abs().sum() > 0


def test_perceptual_backbone_without_vgg_weights_uses_imagenet_lite0(tmp_path, monkeypatch):
    from wastegan.gan.losses import EfficientNetLiteFeatures, build_perceptual_backbone, feature_statistics_distance

    monkeypatch.setattr(torch.hub, "get_dir", lambda: str(tmp_path / "hub"))
    name, net, note = build_perceptual_backbone("auto", None)
    assert name == "efficientnet_lite0" and isinstance(net, EfficientNetLiteFeatures) and "no VGG16" in note
    x = torch.rand(2, 3, 64, 64, requires_grad=True)
    feats = net.train()(x)  # frozen: stays in eval mode, four stages at strides 2-16
    assert not net.net.training and [f.shape[-1] for f in feats] == [32, 16, 8, 4]
    feature_statistics_distance(feats, [f.detach() + 0.1 for f in feats]).backward()
    assert x.grad.abs().sum() > 0 and all(p.grad is None for p in net.parameters())
    assert build_perceptual_backbone("discriminator", None)[1] is None
    with pytest.raises(FileNotFoundError, match="nothing is downloaded"):
        build_perceptual_backbone("vgg16", None)
    with pytest.raises(FileNotFoundError, match="missing.pth"):
        build_perceptual_backbone("auto", str(tmp_path / "missing.pth"))


def test_perceptual_backbone_without_any_weights_names_both_ways_out(tmp_path, monkeypatch):
    import sys

    from wastegan.gan.losses import build_perceptual_backbone
    from wastegan.pretrained import PRETRAINED, PretrainedWeightsError

    monkeypatch.setattr(torch.hub, "get_dir", lambda: str(tmp_path / "hub"))
    monkeypatch.setitem(sys.modules, PRETRAINED["efficientnet_lite0"].module, None)
    with pytest.raises(PretrainedWeightsError, match=r"wastegan\[pretrained\].*perceptual_backbone: discriminator"):
        build_perceptual_backbone("auto", None)


def test_feature_statistics_distance():
    from wastegan.gan.losses import feature_statistics_distance

    feats = [torch.randn(4, 8, 6, 6), torch.randn(4, 16, 3, 3)]
    assert feature_statistics_distance(feats, feats).item() == pytest.approx(0.0, abs=1e-10)
    assert feature_statistics_distance([f + 1 for f in feats], feats).item() > 0


def test_r1_of_patch_scores_is_r1_of_their_mean_per_sample():
    from wastegan.gan.losses import r1_penalty
    from wastegan.gan.train import nonsaturating_d_loss, nonsaturating_g_loss

    x = torch.randn(3, 2, 4, 4, requires_grad=True)
    patches = (x.flatten(1)[:, :6] * torch.arange(1.0, 7.0)) ** 2  # (B, 6) patch scores
    per_sample = patches.mean(1)
    (grad,) = torch.autograd.grad(per_sample.sum(), x, retain_graph=True)
    expected = grad.pow(2).flatten(1).sum(1).mean()
    torch.testing.assert_close(r1_penalty(patches, x), expected)
    torch.testing.assert_close(r1_penalty(per_sample, x), expected)
    # the logistic losses: softplus(-D(real)) + softplus(D(fake)) for D, softplus(-D(fake)) for G
    real, fake = torch.tensor([2.0, 0.0]), torch.tensor([-1.0, 0.0])
    d_real, d_fake = nonsaturating_d_loss(real, fake)
    assert float(d_real) == pytest.approx((math.log1p(math.exp(-2.0)) + math.log(2)) / 2)
    assert float(d_fake) == pytest.approx((math.log1p(math.exp(-1.0)) + math.log(2)) / 2)
    assert float(nonsaturating_g_loss(fake)) == pytest.approx((math.log1p(math.exp(1.0)) + math.log(2)) / 2)
