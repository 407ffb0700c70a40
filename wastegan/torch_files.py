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
        raise error(f"{path}: not a readable {what} ({err})") from None
