"""Datasets behind one interface: the generated corpus, VOCASET and BIWI (FaceFormer layout)."""
from .base import SPLITS, VISEME_CLASSES, VISEME_ID, DatasetError, FaceDataset, Sequence, open_dataset
from .augment import augment

__all__ = ["SPLITS", "VISEME_CLASSES", "VISEME_ID", "DatasetError", "FaceDataset", "Sequence",
           "open_dataset", "augment"]
