"""Reading PyTorch files (checkpoints, weights) with one error for "this file cannot be read"."""

from __future__ import annotations

import os


def load_torch_file(path: str | os.PathLike, what: str, error: type[Exception] = ValueError):
    """``torch.load`` on the CPU with ``weights_only=True`` (tensors and builtins only).

    Any failure to read the file (truncated zip, pickle garbage, another file type) raises ``error``
    with ``"PATH: not a readable WHAT (the reason)"``; the caller checks that the file exists and
    what the loaded object holds.
    """
    import torch

    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # noqa: BLE001 - any unpickling failure means "not a file we can use"
        raise error(f"{path}: not a readable {what} ({_reason(err)})") from None


def _reason(err: Exception) -> str:
    """The informative line of torch.load's error (its weights-only failures are a page of advice)."""
    text = str(err).strip()
    marker = "WeightsUnpickler error:"
    if marker in text:
        detail = next((line.strip() for line in text.split(marker, 1)[1].splitlines() if line.strip()), "")
        return f"unpickling failed: {detail}" if detail else "unpickling failed"
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    return lines[0] if lines else type(err).__name__
