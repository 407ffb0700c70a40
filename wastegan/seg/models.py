"""Segmentation networks by name: segmentation_models_pytorch heads over smp / timm encoders.

The paper compares two heads (U-Net, DeepLabV3+) over four encoders (ResNet-50, EfficientNet-B0,
MobileNetV3-Large, MobileViTv2) — ``PAPER_MODELS`` lists the eight combinations. Any other smp encoder
name (e.g. ``resnet18``) or timm model behind smp's ``tu-`` prefix also works (small ones serve tests).

No weights are downloaded: encoders start from random initialisation (``encoder_weights=None``),
from the ImageNet weights of an installed package (``encoder_weights="imagenet"``, ``wastegan.pretrained``:
EfficientNet-Lite0/1/2 as ``tu-tf_efficientnet_lite0`` ...), or from a local weights file
(``load_encoder_weights``). The input normalisation belongs to the weights (``input_normalization``).
"""

from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import Any

import torch
from torch import nn

from wastegan.pretrained import (
    IMAGENET_MEAN,
    IMAGENET_STD,
    IMAGENET_WEIGHTS,
    PretrainedWeights,
    PretrainedWeightsError,
    weights_for_encoder,
)
from wastegan.torch_files import load_torch_file

log = logging.getLogger(__name__)

ARCHS = ("Unet", "DeepLabV3Plus")

# smp 0.6 dropped its own "timm-mobilenetv3_*" encoders; the timm model behind "tu-" is the same network.
ENCODER_ALIASES = {
    "timm-mobilenetv3_large_100": "tu-mobilenetv3_large_100",
    "mobilenetv3_large_100": "tu-mobilenetv3_large_100",
    "mobilevitv2_100": "tu-mobilevitv2_100",
}
PAPER_ENCODERS = ("resnet50", "efficientnet-b0", "tu-mobilenetv3_large_100", "tu-mobilevitv2_100")
PAPER_MODELS: tuple[tuple[str, str], ...] = tuple((a, e) for a in ARCHS for e in PAPER_ENCODERS)


def canonical_arch(name: str) -> str:
    """Case-insensitive head name -> its smp class name (``deeplabv3plus`` -> ``DeepLabV3Plus``)."""
    for arch in ARCHS:
        if name.lower().replace("-", "").replace("_", "") == arch.lower():
            return arch
    raise ValueError(f"unknown segmentation head {name!r}; expected one of {', '.join(ARCHS)}")


def canonical_encoder(name: str) -> str:
    """Resolve aliases and check that smp (or timm, for ``tu-`` names) knows the encoder."""
    name = ENCODER_ALIASES.get(name, name)
    if name.startswith("tu-"):
        import timm

        if not timm.is_model(name[3:]):
            raise ValueError(f"unknown encoder {name!r}: timm has no model {name[3:]!r}")
        return name
    import segmentation_models_pytorch as smp

    known = smp.encoders.get_encoder_names()
    if name not in known:
        raise ValueError(
            f"unknown encoder {name!r}; the paper's encoders are {', '.join(PAPER_ENCODERS)} "
            f"(smp 0.6 also knows e.g. resnet18, efficientnet-b1, mobilenet_v2, or any timm model as tu-NAME)"
        )
    return name


def model_slug(arch: str, encoder: str) -> str:
    """File-system friendly name of a (head, encoder) pair, e.g. ``DeepLabV3Plus-tu-mobilenetv3_large_100``."""
    return f"{canonical_arch(arch)}-{canonical_encoder(encoder)}"


def head_options(arch: str, atrous_rates: tuple[int, ...] | list[int] | None = None,
                 decoder_channels: int | tuple[int, ...] | list[int] | None = None) -> dict[str, Any]:
    """Keyword arguments of the smp head beyond its defaults (stored in checkpoints as ``model_options``).

    ``atrous_rates`` are DeepLabV3+'s ASPP dilations (smp default 12, 24, 36, chosen for 512² inputs at
    stride 16). A 64² training patch is a 4x4 map at stride 16, where a dilation of 12 reads only zero
    padding, while the whole 213x160 frame at inference is 14x10: rates such as 1, 2, 3 keep the two alike.

    ``decoder_channels`` set the decoder's width: five stage widths for U-Net (smp default 256, 128, 64,
    32, 16), one width for DeepLabV3+ (default 256). The decoder runs at high resolution, so on a CPU its
    width costs as much inference time as the encoder (U-Net/ResNet-18 over a 224x160 frame: 79 ms with the
    default widths, 49 ms with 128, 64, 32, 16, 8; one thread).
    """
    arch = canonical_arch(arch)
    options: dict[str, Any] = {}
    if atrous_rates is not None:
        if arch != "DeepLabV3Plus":
            raise ValueError(f"atrous_rates apply to DeepLabV3Plus only, not {arch}")
        rates = [int(r) for r in atrous_rates]
        if len(rates) != 3 or min(rates) < 1:
            raise ValueError(f"atrous_rates must be three dilations >= 1, got {list(atrous_rates)}")
        options["decoder_atrous_rates"] = rates
    if decoder_channels is not None:
        if arch == "Unet":
            widths = [int(c) for c in decoder_channels] if not isinstance(decoder_channels, int) else []
            if len(widths) != 5 or min(widths) < 1:
                raise ValueError(f"decoder_channels of a Unet must be five widths >= 1, got {decoder_channels}")
            options["decoder_channels"] = widths
        else:
            if not isinstance(decoder_channels, int) or decoder_channels < 1:
                raise ValueError(f"decoder_channels of a DeepLabV3Plus must be one width >= 1, got {decoder_channels}")
            options["decoder_channels"] = int(decoder_channels)
    return options


def build_model(arch: str, encoder: str, num_classes: int,
                encoder_weights: str | os.PathLike | None = None,
                options: dict[str, Any] | None = None) -> nn.Module:
    """A randomly initialised smp model ``arch`` over ``encoder`` with ``num_classes`` output channels.

    ``encoder_weights`` is ``"imagenet"`` (the installed ImageNet weights of the encoder,
    ``load_pretrained_encoder``) or an optional local file with encoder parameters (``load_encoder_weights``);
    nothing is ever fetched from the network. ``options`` are extra head arguments (``head_options``).
    """
    import segmentation_models_pytorch as smp

    arch, encoder = canonical_arch(arch), canonical_encoder(encoder)
    if num_classes < 2:
        raise ValueError(f"num_classes must be >= 2, got {num_classes}")
    model = getattr(smp, arch)(encoder_name=encoder, encoder_weights=None, in_channels=3, classes=num_classes,
                               **(options or {}))
    if encoder_weights == IMAGENET_WEIGHTS:
        load_pretrained_encoder(model, weights_for_encoder(encoder))
    elif encoder_weights is not None:
        load_encoder_weights(model, encoder_weights)
    else:
        log.info("encoder %s starts from random weights (no pretrained file given)", encoder)
    return model


def input_normalization(encoder: str, encoder_weights: str | os.PathLike | None) -> tuple[tuple, tuple]:
    """(mean, std) a network over ``encoder`` normalises its [0, 1] RGB input with: the pretrained weights'
    own statistics for ``"imagenet"`` (EfficientNet-Lite: [-1, 1]); ImageNet mean / std otherwise, the
    convention smp's and torchvision's encoders (and their checkpoints) use."""
    if encoder_weights == IMAGENET_WEIGHTS:
        weights = weights_for_encoder(canonical_encoder(encoder))
        return tuple(weights.mean), tuple(weights.std)
    return IMAGENET_MEAN, IMAGENET_STD


def describe_encoder_weights(encoder: str, encoder_weights: str | os.PathLike | None) -> str:
    """One line saying where an encoder's initial weights come from (for logs)."""
    if encoder_weights == IMAGENET_WEIGHTS:
        weights = weights_for_encoder(canonical_encoder(encoder))
        return f"ImageNet ({weights.record()['package']}, {weights.path()}), input normalised to [-1, 1]"
    if encoder_weights is None:
        return "random initialisation (nothing is downloaded; --encoder-weights imagenet for pretrained)"
    return f"local file {encoder_weights}"


def load_pretrained_encoder(model: nn.Module, weights: PretrainedWeights) -> None:
    """Fill every parameter and buffer of the smp model's timm encoder (``model.encoder.model``, a
    features-only ``weights.timm_model``) from the installed ImageNet file; the classifier head of the file
    is not part of the encoder. Raises PretrainedWeightsError naming any encoder tensor left unfilled."""
    target = getattr(model.encoder, "model", None)
    if target is None:
        raise PretrainedWeightsError(f"{weights.name} weights need the timm encoder {weights.smp_encoder}")
    state = weights.timm_state_dict()
    own = target.state_dict()
    missing = [k for k in own if k not in state or state[k].shape != own[k].shape]
    if missing:
        raise PretrainedWeightsError(f"{weights.path()}: the encoder's {', '.join(missing[:3])} ... "
                                     f"({len(missing)} tensors) have no counterpart in the weights")
    target.load_state_dict({k: state[k] for k in own})
    log.info("encoder %s: ImageNet weights from %s (%s, %d tensors)", weights.smp_encoder, weights.path(),
             weights.record()["package"], len(own))


def output_stride(model: nn.Module) -> int:
    """Input height/width must be a multiple of this (the encoder's total downsampling)."""
    return int(getattr(model.encoder, "output_stride", 32))


def load_encoder_weights(model: nn.Module, path: str | os.PathLike) -> dict[str, int]:
    """Load encoder parameters from a local file into ``model.encoder``.

    Accepts a plain state dict or one nested under ``state_dict`` / ``model``; keys may be those of the
    bare backbone (torchvision / timm checkpoints) or of smp's encoder. Classifier heads and other keys
    that the encoder lacks are skipped. Raises ValueError when no parameter name or shape matches.
    Returns counts {"loaded", "skipped", "missing"} (also logged).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"encoder weights file not found: {path}")
    state = load_torch_file(path, "PyTorch weights file")
    for key in ("state_dict", "model"):
        if isinstance(state, dict) and isinstance(state.get(key), dict):
            state = state[key]
    if not isinstance(state, dict):
        raise ValueError(f"{path}: expected a state dict of tensors, got {type(state).__name__}")
    # timm encoders sit one level down in smp (``encoder.model``); smp's own encoders are the backbone.
    target = model.encoder.model if hasattr(model.encoder, "model") else model.encoder
    own = target.state_dict()
    prefixes = ("", "encoder.", "model.", "encoder.model.", "backbone.")
    usable: dict[str, torch.Tensor] = {}
    for key, value in state.items():
        for prefix in prefixes:
            name = key[len(prefix):] if key.startswith(prefix) else None
            if name is not None and name in own and torch.is_tensor(value) and own[name].shape == value.shape:
                usable[name] = value
                break
    if not usable:
        raise ValueError(f"{path}: no parameter matches the {type(target).__name__} encoder (names or shapes differ)")
    target.load_state_dict(usable, strict=False)
    counts = {"loaded": len(usable), "skipped": len(state) - len(usable), "missing": len(own) - len(usable)}
    log.info("encoder weights from %s: %d tensors loaded, %d skipped, %d left at random init",
             path, counts["loaded"], counts["skipped"], counts["missing"])
    return counts
