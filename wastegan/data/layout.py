"""The on-disk dataset layout (ZeroWaste-f compatible) and the readers/writers for one frame.

    ROOT/{train,val,test}/data/NAME.png      RGB 8-bit
    ROOT/{train,val,test}/sem_seg/NAME.png   single channel, values in {0..4, 255}
    ROOT/{train,val,test}/depth/NAME.png     optional, uint16 millimetres (0 = no reading)
    ROOT/meta.json                           classes, camera, domain, seeds, tool version
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from wastegan import atomic
from wastegan.classes import NUM_CLASSES, VALID_MASK_VALUES

SPLITS = ("train", "val", "test")
# Frame and sample names carry six digits (``000123``, ``gan_000123``): a set holds at most this many.
MAX_FRAMES = 1_000_000
IMAGE_DIR, MASK_DIR, DEPTH_DIR = "data", "sem_seg", "depth"
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")


class DatasetError(ValueError):
    """Invalid dataset content; the message names the offending file and what was expected."""


@dataclasses.dataclass(frozen=True)
class Frame:
    name: str
    image: Path
    mask: Path | None
    depth: Path | None


def _index_folder(folder: Path) -> dict[str, Path]:
    if not folder.is_dir():
        return {}
    return {p.stem: p for p in sorted(folder.iterdir())
            if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES and not p.name.startswith(".")}


def split_dir(root: str | os.PathLike, split: str) -> Path:
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}; expected one of {', '.join(SPLITS)}")
    return Path(root) / split


def list_frames(root: str | os.PathLike, split: str, require_masks: bool = True) -> list[Frame]:
    """All frames of one split, sorted by name. Raises DatasetError on a missing/empty split or orphans."""
    folder = split_dir(root, split)
    if not folder.is_dir():
        raise DatasetError(f"{folder}: split {split!r} not found (expected folders {IMAGE_DIR}/ and {MASK_DIR}/)")
    images = _index_folder(folder / IMAGE_DIR)
    masks = _index_folder(folder / MASK_DIR)
    depths = _index_folder(folder / DEPTH_DIR)
    if not images:
        raise DatasetError(f"{folder / IMAGE_DIR}: split {split!r} is empty (no .png/.jpg images)")
    orphans = sorted(set(masks) - set(images))
    if orphans:
        expected = folder / IMAGE_DIR / f"{orphans[0]}.png"
        raise DatasetError(f"{masks[orphans[0]]}: mask without an image (expected {expected})")
    if require_masks:
        missing = sorted(set(images) - set(masks))
        if missing:
            raise DatasetError(f"{images[missing[0]]}: image without a mask in {folder / MASK_DIR}/")
    return [Frame(name, images[name], masks.get(name), depths.get(name)) for name in sorted(images)]


def read_image(path: str | os.PathLike) -> np.ndarray:
    """RGB uint8 (H, W, 3). Raises DatasetError if the file is missing or not a readable image."""
    path = Path(path)
    data = cv2.imread(str(path), cv2.IMREAD_UNCHANGED) if path.is_file() else None
    if data is None:
        raise DatasetError(f"{path}: missing or not a readable image")
    if data.dtype != np.uint8:
        raise DatasetError(f"{path}: expected an 8-bit image, got {data.dtype}")
    if data.ndim == 2:
        return cv2.cvtColor(data, cv2.COLOR_GRAY2RGB)
    if data.shape[2] == 4:
        return cv2.cvtColor(data, cv2.COLOR_BGRA2RGB)
    return cv2.cvtColor(data, cv2.COLOR_BGR2RGB)


def read_mask(path: str | os.PathLike, validate: bool = True) -> np.ndarray:
    """Class ids uint8 (H, W) with values in {0..4, 255}. Raises DatasetError naming the file otherwise."""
    path = Path(path)
    data = cv2.imread(str(path), cv2.IMREAD_UNCHANGED) if path.is_file() else None
    if data is None:
        raise DatasetError(f"{path}: missing or not a readable mask image")
    if data.ndim == 3:
        # ZeroWaste masks are sometimes saved as 3 identical channels.
        if not (np.array_equal(data[..., 0], data[..., 1]) and np.array_equal(data[..., 0], data[..., -1])):
            raise DatasetError(f"{path}: expected a single-channel mask of class ids, got {data.shape[2]} channels")
        data = data[..., 0]
    if data.dtype != np.uint8:
        if data.max(initial=0) > 255:
            raise DatasetError(f"{path}: mask values above 255 ({data.dtype})")
        data = data.astype(np.uint8)
    if validate:
        bad = sorted(set(np.unique(data).tolist()) - VALID_MASK_VALUES)
        if bad:
            raise DatasetError(
                f"{path}: mask value(s) {bad[:8]} outside the class ids 0..{NUM_CLASSES - 1} and 255 (ignore)"
            )
    return data


def read_depth(path: str | os.PathLike) -> np.ndarray:
    """Depth in metres float32 (H, W); pixels with no reading (0) are NaN."""
    path = Path(path)
    data = cv2.imread(str(path), cv2.IMREAD_UNCHANGED) if path.is_file() else None
    if data is None:
        raise DatasetError(f"{path}: missing or not a readable depth image")
    if data.dtype != np.uint16 or data.ndim != 2:
        raise DatasetError(
            f"{path}: expected single-channel uint16 depth in millimetres, got {data.dtype} {data.shape}"
        )
    depth = data.astype(np.float32) / 1000.0
    depth[data == 0] = np.nan
    return depth


def depth_to_png16(depth_m: np.ndarray) -> np.ndarray:
    """Metres (inf/NaN/<=0 = no reading) -> uint16 millimetres with 0 for no reading."""
    depth_m = np.asarray(depth_m, dtype=np.float64)
    valid = np.isfinite(depth_m) & (depth_m > 0) & (depth_m < 65.535)
    out = np.zeros(depth_m.shape, dtype=np.uint16)
    out[valid] = np.round(depth_m[valid] * 1000.0).astype(np.uint16)
    return out


def write_frame(root: str | os.PathLike, split: str, name: str, rgb: np.ndarray, mask: np.ndarray,
                depth_m: np.ndarray | None = None) -> Frame:
    """Write one frame atomically. The image is written last, so a frame counts as complete
    (see ``frame_is_complete``) only once all its files exist."""
    folder = split_dir(root, split)
    rgb = np.asarray(rgb)
    mask = np.asarray(mask)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f"frame {name}: expected RGB uint8 (H, W, 3), got {rgb.dtype} {rgb.shape}")
    if mask.shape != rgb.shape[:2]:
        raise ValueError(f"frame {name}: mask shape {mask.shape} differs from image {rgb.shape[:2]}")
    bad = sorted(set(np.unique(mask).tolist()) - VALID_MASK_VALUES)
    if bad:
        raise ValueError(f"frame {name}: mask values {bad[:8]} are not class ids")
    depth_path = None
    if depth_m is not None:
        depth_path = folder / DEPTH_DIR / f"{name}.png"
        atomic.write_png(depth_path, depth_to_png16(depth_m))
    mask_path = folder / MASK_DIR / f"{name}.png"
    atomic.write_png(mask_path, mask.astype(np.uint8))
    image_path = folder / IMAGE_DIR / f"{name}.png"
    atomic.write_png(image_path, rgb)
    return Frame(name, image_path, mask_path, depth_path)


def check_set_size(root: str | os.PathLike, n: int, bytes_per_frame: int, option: str = "--n") -> None:
    """Refuse a set of ``n`` frames that cannot be named (``MAX_FRAMES``) or that would not fit on the disk of
    ``root`` at ``bytes_per_frame`` (a lower bound of one frame's files), before anything is written."""
    import shutil

    if not 1 <= n <= MAX_FRAMES:
        raise ValueError(f"{option} must be in [1, {MAX_FRAMES}] (frame names have six digits), got {n}")
    existing = Path(root)
    while not existing.exists():
        existing = existing.parent
    free = shutil.disk_usage(existing).free
    if n * bytes_per_frame > free:
        raise ValueError(f"{option} {n}: at least {n * bytes_per_frame / 1e9:.1f} GB of frames, but {existing} has "
                         f"{free / 1e9:.1f} GB free")


def frame_is_complete(root: str | os.PathLike, split: str, name: str, with_depth: bool) -> bool:
    folder = split_dir(root, split)
    needed = [folder / IMAGE_DIR / f"{name}.png", folder / MASK_DIR / f"{name}.png"]
    if with_depth:
        needed.append(folder / DEPTH_DIR / f"{name}.png")
    return all(p.is_file() for p in needed)


def read_json_object(path: Path, where: str, error: type[ValueError] = ValueError,
                     expected: str = "a JSON object") -> dict[str, Any]:
    """The JSON object in ``path``; ``error`` with ``where`` (how the user named the file) when it is not one."""
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise error(f"{where}: not valid JSON ({err})") from None
    if not isinstance(data, dict):
        raise error(f"{where}: expected {expected}, got a {type(data).__name__}")
    return data


def read_meta(root: str | os.PathLike) -> dict[str, Any]:
    """Contents of ROOT/meta.json, or {} when absent (the real ZeroWaste-f has none)."""
    path = Path(root) / "meta.json"
    if not path.is_file():
        return {}
    return read_json_object(path, str(path), DatasetError, "a JSON object (classes, camera, ...)")


def write_meta(root: str | os.PathLike, meta: dict[str, Any]) -> None:
    atomic.write_json(Path(root) / "meta.json", meta)
