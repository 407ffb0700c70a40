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
from wastegan.data.loader import SegmentationDataset, resize_pair, resize_short_side
from wastegan.data.stats import class_frequencies, plot_class_frequencies

__all__ = [
    "SPLITS", "DatasetError", "Frame", "list_frames", "read_depth", "read_image", "read_mask",
    "read_meta", "write_frame", "write_meta", "check_dataset", "SegmentationDataset",
    "resize_pair", "resize_short_side", "class_frequencies", "plot_class_frequencies",
]
