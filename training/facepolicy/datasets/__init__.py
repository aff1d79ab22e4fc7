"""Datasets behind one interface: the generated corpus, VOCASET and BIWI (FaceFormer layout)."""
from .augment import augment, pad_with_silence
from .base import SPLITS, VISEME_CLASSES, VISEME_ID, DatasetError, FaceDataset, Sequence, open_dataset

__all__ = ["SPLITS", "VISEME_CLASSES", "VISEME_ID", "DatasetError", "FaceDataset", "Sequence",
           "open_dataset", "augment", "pad_with_silence"]
