"""Shapes and equivalences of the generator and discriminators, for every preset."""

import pytest
import torch
import torch.nn.functional as F

from wastegan.classes import NUM_CLASSES
from wastegan.config import to_dict
from wastegan.gan.config import load_preset, preset_names
from wastegan.gan.discriminator import minibatch_stddev
from wastegan.gan.generator import Generator, build_generator
from wastegan.gan.modulated import Blur, ModulatedConv2d, SkipHeads
from wastegan.gan.sampling import sample_inputs
from wastegan.gan.train import build_discriminators

torch.set_num_threads(1)  # the tests share 2 cores with others; one thread avoids OpenMP spin contention

EXPECTED_PRESETS = {"wastegan", "semanticgan", "no_genxl", "no_slog", "k1", "alpha05", "alpha1", "no_lq",
                    "no_limc", "tiny", "wastegan_cpu", "semanticgan_cpu", "no_limc_cpu", "no_genxl_cpu",
                    "no_guard_cpu"}


def test_all_presets_exist_and_semanticgan_matches_the_paper_baseline():
    assert EXPECTED_PRESETS <= set(preset_names())
    w, s = load_preset("wastegan"), load_preset("semanticgan")
    assert (w.model.layers_per_block, w.model.d_output, w.model.slog_a) == (3, "slog", 2.0)
    assert (w.loss.k, w.loss.alpha) == (0.5, 0.8)
    assert (w.model.d_latent, w.model.mapping_layers, w.train.batch_size) == (512, 8, 8)
    assert (w.train.lr_g, w.train.lr_d, w.train.lr_mapping, tuple(w.train.betas)) == (1e-4, 1e-4, 1e-6, (0.0, 0.99))
    assert (s.model.layers_per_block, s.model.d_output, s.loss.k) == (2, "linear", 1.0)
    assert s.loss.perceptual_weight == s.loss.sharpness_weight == s.loss.imc_weight == 0
    assert s.loss.seg_stop_image_grad and not w.loss.seg_stop_image_grad


def test_unknown_preset_key_and_name_are_clear_errors(tmp_path):
    with pytest.raises(ValueError, match="unknown preset"):
        load_preset("nope")
    bad = tmp_path / "bad.yaml"
    bad.write_text("model:\n  resolutoin: 64\n")
    with pytest.raises(ValueError, match="resolutoin"):
        load_preset(str(bad))
    bad.write_text("model:\n  slog_a: true\n")
    with pytest.raises(ValueError, match="slog_a"):
        load_preset(str(bad))


@pytest.mark.parametrize("name", sorted(EXPECTED_PRESETS))
def test_every_preset_builds_and_has_the_right_shapes(name):
    cfg = load_preset(name)
    if name != "tiny":  # big presets: the same code at a small resolution keeps the test fast
        small = 16 if cfg.model.d_seg_kind == "resnet" else 2 ** (2 + cfg.model.d_seg_scales)  # 8² patches last
        cfg = load_preset(name, {"model": {"resolution": small}})
    torch.manual_seed(0)
    g = build_generator(cfg.model)
    d_rgb, d_seg = build_discriminators(cfg)
    r, b = cfg.model.resolution, 2
    rgb, logits = g(torch.randn(b, cfg.model.d_latent), mixing_prob=cfg.model.style_mixing_prob)
    assert rgb.shape == (b, 3, r, r) and logits.shape == (b, NUM_CLASSES, r, r)
    assert torch.isfinite(rgb).all() and torch.isfinite(logits).all()
    scores = d_rgb(rgb)
    assert scores.shape == (b,)
    seg_scores, feats = d_seg(torch.cat([rgb, torch.softmax(logits, 1)], 1), return_features=True)
    if cfg.model.d_seg_kind == "multiscale_patch":  # one score per patch of every scale
        patches = sum((r // 2 ** i // 8) ** 2 for i in range(cfg.model.d_seg_scales))
        assert seg_scores.shape == (b, patches) and len(feats) == 3 * cfg.model.d_seg_scales
    else:
        assert seg_scores.shape == (b,) and feats[-1].shape[-1] == 4
    per_block = cfg.model.layers_per_block
    assert all(len(block.layers) == per_block for block in g.synthesis.blocks[1:])


def test_cpu_presets_cut_patches_at_the_segmenters_scale_and_differ_only_where_named():
    w, s, guard_off = load_preset("wastegan_cpu"), load_preset("semanticgan_cpu"), load_preset("no_guard_cpu")
    for cfg in (w, s, guard_off, load_preset("no_limc_cpu"), load_preset("no_genxl_cpu")):
        assert (cfg.model.scale, cfg.model.resolution, cfg.train.metrics_every) == (160, 64, 250)
    assert w.loss.collapse_guard and w.loss.range_weight > 0 and not guard_off.loss.collapse_guard
    assert (w.loss.adversarial, w.model.d_seg_kind) == ("cadv", "resnet")
    assert (s.loss.adversarial, s.model.d_seg_kind) == ("nonsaturating", "multiscale_patch")
    assert s.loss.seg_stop_image_grad and s.loss.imc_weight == 0 and not s.loss.collapse_guard
    assert load_preset("no_limc_cpu").loss.imc_weight == 0 and load_preset("no_genxl_cpu").model.layers_per_block == 2
    # the paper presets keep the guard off; every field of ablation differs from wastegan_cpu only as named
    assert not load_preset("wastegan").loss.collapse_guard
    assert to_dict(guard_off)["model"] == to_dict(w)["model"] and to_dict(guard_off)["train"] == to_dict(w)["train"]
    assert {k for k, v in to_dict(guard_off)["loss"].items() if to_dict(w)["loss"][k] != v} == {"collapse_guard"}


def test_scale_and_new_options_are_validated(tmp_path):
    with pytest.raises(ValueError, match="model.resolution .*model.scale=32"):
        load_preset("tiny", {"model": {"resolution": 64, "scale": 32}})
    assert load_preset("tiny", {"model": {"resolution": 32, "scale": 32}}).model.scale == 32
    for section, key, value in (("model", "d_seg_kind", "pix2pix"), ("loss", "adversarial", "wasserstein"),
                                ("loss", "r1_on", "all"), ("loss", "r1_every", 0), ("loss", "share_ema", 1.0)):
        with pytest.raises(ValueError, match=key):
            load_preset("tiny", {section: {key: value}})


def test_a_checkpoint_config_without_scale_takes_its_resolution_as_scale():
    from wastegan.gan.config import config_from_dict

    data = to_dict(load_preset("tiny"))
    del data["model"]["scale"]
    cfg = config_from_dict(data)
    assert cfg.model.scale == cfg.model.resolution == 32
    data["model"]["scale"] = 96
    assert config_from_dict(data).model.scale == 96


def test_multiscale_patch_discriminator_scores_every_patch_of_every_scale():
    from wastegan.gan.discriminator import MultiScalePatchDiscriminator

    d = MultiScalePatchDiscriminator(32, 8, width=8, scales=2)
    scores, feats = d(torch.randn(3, 8, 32, 32), return_features=True)
    assert scores.shape == (3, 16 + 4) and [f.shape[-1] for f in feats] == [16, 8, 4, 8, 4, 2]
    assert d(torch.randn(1, 8, 32, 32)).shape == (1, 20)
    with pytest.raises(ValueError, match="expects"):
        d(torch.randn(1, 8, 16, 16))
    with pytest.raises(ValueError, match="needs resolution >= 16"):
        MultiScalePatchDiscriminator(8, 8, scales=2)


def test_wastegan_preset_at_its_native_resolution():
    cfg = load_preset("wastegan")
    g = build_generator(cfg.model)
    assert cfg.model.resolution == 128 and max(g.synthesis.channels.values()) <= 256
    with torch.inference_mode():
        rgb, logits = g(torch.randn(1, 512))
    assert rgb.shape == (1, 3, 128, 128) and logits.shape == (1, 5, 128, 128)


def _grouped_reference(conv: ModulatedConv2d, x: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """StyleGAN2's literal form: per-sample modulated+demodulated weights run as a grouped conv."""
    b, c_in, h, wd = x.shape
    s = conv.affine(w)  # (B, C_in)
    weight = conv.weight[None] * conv.scale * s[:, None, :, None, None]  # (B, C_out, C_in, k, k)
    if conv.demodulate:
        weight = weight * torch.rsqrt(weight.pow(2).sum(dim=(2, 3, 4), keepdim=True) + conv.eps)
    c_out, k = weight.shape[1], weight.shape[-1]
    if conv.upsample:
        wt = weight.transpose(1, 2).reshape(b * c_in, c_out, k, k)
        y = F.conv_transpose2d(x.reshape(1, b * c_in, h, wd), wt, stride=2, groups=b)
        y = y.reshape(b, c_out, y.shape[-2], y.shape[-1])
        # StyleGAN2's blur: pad 1, depthwise [1,3,3,1]^T [1,3,3,1] / 64, times 4 for the zero-stuffed grid.
        k1 = torch.tensor([1.0, 3.0, 3.0, 1.0], dtype=y.dtype)
        kernel = (torch.outer(k1, k1) / 64 * 4).expand(c_out, 1, 4, 4)
        return F.conv2d(F.pad(y, (1, 1, 1, 1)), kernel, groups=c_out)
    y = F.conv2d(x.reshape(1, b * c_in, h, wd), weight.reshape(b * c_out, c_in, k, k), padding=conv.padding, groups=b)
    return y.reshape(b, c_out, h, wd)


@pytest.mark.parametrize("upsample,demodulate", [(False, True), (True, True), (False, False)])
def test_fast_modulated_conv_equals_per_sample_weights(upsample, demodulate):
    torch.manual_seed(0)
    conv = ModulatedConv2d(6, 5, 3, d_style=8, demodulate=demodulate, upsample=upsample).double()
    with torch.no_grad():
        conv.affine.weight.normal_()  # styles far from 1 make the check meaningful
    x, w = torch.randn(3, 6, 7, 7, dtype=torch.float64), torch.randn(3, 8, dtype=torch.float64)
    fast = conv(x, w)
    assert fast.shape == ((3, 5, 14, 14) if upsample else (3, 5, 7, 7))
    assert torch.allclose(fast, _grouped_reference(conv, x, w), atol=1e-10)


def test_separable_blur_equals_the_binomial_kernel():
    x = torch.randn(2, 3, 9, 9, dtype=torch.float64)
    k1 = torch.tensor([1.0, 3.0, 3.0, 1.0], dtype=torch.float64)
    ref = F.conv2d(F.pad(x, (1, 1, 1, 1)), (torch.outer(k1, k1) / 64).expand(3, 1, 4, 4), groups=3)
    assert torch.allclose(Blur(3)(x), ref, atol=1e-12) and ref.shape[-1] == 8


def test_skip_heads_equal_two_modulated_1x1_convs():
    torch.manual_seed(0)
    heads = SkipHeads(6, 5, d_style=8).double()
    x, w = torch.randn(2, 6, 4, 4, dtype=torch.float64), torch.randn(2, 8, dtype=torch.float64)
    rgb, seg = heads(x, w)
    for out, affine, weight, bias in ((rgb, heads.rgb_affine, heads.rgb_weight, heads.rgb_bias),
                                      (seg, heads.seg_affine, heads.seg_weight, heads.seg_bias)):
        ref = torch.stack([F.conv2d(x[i:i + 1] * affine(w)[i][None, :, None, None],
                                    (weight * heads.scale)[:, :, None, None], bias)[0] for i in range(2)])
        assert torch.allclose(out, ref, atol=1e-12)


def test_genxl_has_one_more_layer_per_block_than_stylegan2():
    g3 = Generator(32, 16, 2, 5, layers_per_block=3, channel_base=128, channel_max=16)
    g2 = Generator(32, 16, 2, 5, layers_per_block=2, channel_base=128, channel_max=16)
    assert [len(b.layers) for b in g3.synthesis.blocks] == [2, 3, 3, 3]
    assert [len(b.layers) for b in g2.synthesis.blocks] == [1, 2, 2, 2]
    assert g3.synthesis.n_styles == 12 and g2.synthesis.n_styles == 8


def test_style_mixing_changes_output_and_samples_do_not_depend_on_their_batch():
    torch.manual_seed(0)
    g = Generator(16, 16, 2, 5, 3, channel_base=64, channel_max=16).eval()
    z = torch.randn(2, 16)
    with torch.no_grad():
        torch.manual_seed(1)
        plain = g(z, mixing_prob=0.0, noise=None)[0]
        torch.manual_seed(1)
        mixed = g(z, mixing_prob=1.0, noise=None)[0]
        assert not torch.allclose(plain, mixed)
        z_all, noise_all = sample_inputs(g, seed=5, indices=[0, 1, 2])
        z_one, noise_one = sample_inputs(g, seed=5, indices=[2])
        assert torch.equal(z_all[2:], z_one)
        assert all(torch.equal(a[2:], b) for a, b in zip(noise_all, noise_one))


def test_minibatch_stddev_appends_one_channel_for_any_batch():
    for b in (1, 2, 3, 6, 8):
        assert minibatch_stddev(torch.randn(b, 4, 4, 4)).shape == (b, 5, 4, 4)


def test_bad_resolution_is_rejected():
    with pytest.raises(ValueError, match="power of two"):
        Generator(48, 16, 2, 5)
