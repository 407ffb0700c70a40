"""Atomic file writes: write to a temporary file in the same folder, then rename over the target.

A reader never sees a half-written file, and a crash mid-write leaves the previous version intact.
Temporary files are named ``.NAME.XXXXXXXX.tmp`` (hidden, and without the target's suffix unless a
writer needs it to pick the format, like matplotlib), so they never look like data; a kill -9 can
leave one behind, which ``remove_stale_temps`` deletes (writers call it on the folders they own).
A write that fails (a full disk: ``OSError`` ENOSPC; the file-size limit: EFBIG) removes its temporary
file and re-raises with the target's name in the error.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np


def _current_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_UMASK = _current_umask()


@contextlib.contextmanager
def atomic_path(target: str | os.PathLike, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``target``; on success it is renamed to ``target``.

    The temporary name keeps the target's suffix (so writers that pick a format by extension,
    like OpenCV, still work).
    """
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    suffix = target.suffix if suffix is None else suffix
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=f".tmp{suffix}", dir=target.parent)
    os.close(fd)
    # mkstemp makes the file private (0600); give it the permissions a plain open() would have.
    os.chmod(tmp, 0o666 & ~_UMASK)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        os.replace(tmp_path, target)
    except OSError as err:
        if err.filename is None or str(err.filename) == str(tmp_path):
            err.filename = str(target)  # name what the user asked for, not the temporary file
        raise
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


# mkstemp's random part is 8 characters of [a-z0-9_]; the suffix (if any) is the target's.
_TEMP_NAME = re.compile(r"^\..+\.[a-z0-9_]{8}\.tmp(\.[A-Za-z0-9]+)?$")


def is_temp_name(name: str) -> bool:
    """Whether ``name`` is a temporary file of ``atomic_path`` (readers skip these)."""
    return bool(_TEMP_NAME.match(name))


def remove_stale_temps(folder: str | os.PathLike) -> int:
    """Delete ``atomic_path`` temporary files left in ``folder`` (not recursive) by a killed writer;
    returns how many. Call it only while no other process writes there (e.g. under ``folder_lock``)."""
    folder = Path(folder)
    if not folder.is_dir():
        return 0
    removed = 0
    for path in folder.iterdir():
        if path.is_file() and is_temp_name(path.name):
            with contextlib.suppress(FileNotFoundError):
                path.unlink()
                removed += 1
    return removed


def write_bytes(target: str | os.PathLike, data: bytes) -> None:
    with atomic_path(target, suffix="") as tmp:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())


def copy_file(source: str | os.PathLike, target: str | os.PathLike) -> Path:
    """Copy ``source`` to ``target`` atomically (a reader never sees a half-copied file)."""
    with atomic_path(target, suffix="") as tmp:
        shutil.copyfile(source, tmp)
    return Path(target)


def write_text(target: str | os.PathLike, text: str) -> None:
    write_bytes(target, text.encode("utf-8"))


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"cannot serialise {type(obj).__name__} to JSON")


def write_json(target: str | os.PathLike, obj: Any) -> None:
    write_text(target, json.dumps(obj, indent=2, default=_json_default) + "\n")


def write_png(target: str | os.PathLike, image: np.ndarray) -> None:
    """Write an 8-bit RGB/gray or 16-bit gray PNG atomically. RGB input is in RGB order."""
    import cv2

    image = np.asarray(image)
    if image.ndim == 3 and image.shape[2] == 3:
        image = cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
    elif image.ndim == 3 and image.shape[2] == 4:
        image = cv2.cvtColor(image, cv2.COLOR_RGBA2BGRA)
    ok, buf = cv2.imencode(".png", image)
    if not ok:
        raise OSError(f"could not encode PNG for {target}")
    write_bytes(target, buf.tobytes())


def torch_save(target: str | os.PathLike, obj: Any) -> None:
    """``torch.save`` atomically (checkpoints are never half-written)."""
    import io

    import torch

    # Serialised in memory first, then written as bytes: torch's zip writer reports a failed write (a full
    # disk, the file-size limit) as an unspecific RuntimeError, a plain write as the OSError it is.
    buffer = io.BytesIO()
    torch.save(obj, buffer)
    write_bytes(target, buffer.getbuffer())


def save_figure(fig: Any, target: str | os.PathLike, dpi: int = 120) -> Path:
    """Save a matplotlib figure atomically (PNG by the target's suffix) and close it."""
    import matplotlib.pyplot as plt

    target = Path(target)
    with atomic_path(target) as tmp:
        fig.savefig(tmp, dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    return target
