"""Labeled-frame datasets in the ZeroWaste-f layout: listing, reading, validating, loading, statistics."""

from wastegan.data.check import check_dataset
from wastegan.data.layout import (
    SPLITS,
    DatasetError,
    Frame,
    list_frames,
    read_depth,
    read_image,
    read_mask,
    read_meta,
    write_frame,
    write_meta,
)
from wastegan.data.stats import class_frequencies, plot_class_frequencies

_LOADER_NAMES = ("SegmentationDataset", "resize_pair", "resize_short_side")


def __getattr__(name: str):
    # The loader needs torch; importing it lazily keeps `wastegan --help` and `data check` quick.
    if name in _LOADER_NAMES:
        from wastegan.data import loader

        return getattr(loader, name)
    raise AttributeError(f"module 'wastegan.data' has no attribute {name!r}")


__all__ = [
    "SPLITS", "DatasetError", "Frame", "list_frames", "read_depth", "read_image", "read_mask",
    "read_meta", "write_frame", "write_meta", "check_dataset", "SegmentationDataset",
    "resize_pair", "resize_short_side", "class_frequencies", "plot_class_frequencies",
]
