"""Datasets behind one interface: the generated corpus, VOCASET and BIWI (FaceFormer layout)."""
from .augment import augment, pad_with_silence
from .base import SPLITS, DatasetError, FaceDataset, Sequence
from .open import open_dataset

__all__ = ["SPLITS", "DatasetError", "FaceDataset", "Sequence", "open_dataset", "augment", "pad_with_silence"]
