"""Drawing several corpora as one (--data-mix): shares, ids, and the checks that refuse a mix."""
import numpy as np
import pytest

from facepolicy.datasets import DatasetError, Sequence
from facepolicy.datasets.mixture import MixtureDataset, parse_mix
from facepolicy.training.batches import SequencePool


class TinyDataset:
    def __init__(self, n_train: int, fps=30.0, sample_rate=16000, offset=0.0):
        self.fps, self.sample_rate = fps, sample_rate
        self.template = np.zeros((4, 3), np.float32) + offset
        self.lip = np.array([0, 1])
        self.upper_face = np.array([2, 3])
        self.split_ids = {"train": [f"s{i}" for i in range(n_train)], "val": ["v0"], "test": []}

    def ids(self, split):
        return list(self.split_ids[split])

    def __getitem__(self, id):
        return Sequence(id=id, speaker="x", language="en", audio=np.zeros(1600, np.float32),
                        vertices=np.zeros((3, 4, 3), np.float32))


def test_each_part_keeps_its_share_whatever_its_size():
    mix = MixtureDataset([("synthetic", TinyDataset(90), 0.7), ("real", TinyDataset(10), 0.3)])
    ids = mix.ids("train")
    assert len(ids) == 100 and ids[0] == "synthetic/s0" and ids[-1] == "real/s9"
    weights = mix.draw_weights("train")
    assert weights.sum() == pytest.approx(1.0)
    pool = SequencePool(lambda i, r: mix[i], ids, size=8, rng=np.random.default_rng(0), weights=weights)
    drawn = [pool._draw().id for _ in range(4000)]
    real = sum(d.startswith("real/") for d in drawn) / len(drawn)
    assert real == pytest.approx(0.3, abs=0.03)  # 10 % of the ids, 30 % of the draws


def test_a_sequence_is_read_from_its_part_under_the_prefixed_id():
    mix = MixtureDataset([("a", TinyDataset(2), 0.5), ("b", TinyDataset(2), 0.5)])
    assert mix["b/s1"].id == "b/s1"
    with pytest.raises(KeyError):
        mix["c/s1"]


def test_a_part_without_sequences_in_a_split_leaves_its_share_to_the_others():
    mix = MixtureDataset([("a", TinyDataset(3), 0.6), ("b", TinyDataset(0), 0.4)])
    assert mix.draw_weights("train") == pytest.approx(np.full(3, 1 / 3))


def test_unmixed_pools_draw_exactly_as_before():
    ids = [f"s{i}" for i in range(7)]
    pool = SequencePool(lambda i, r: i, ids, size=3, rng=np.random.default_rng(5))
    reference = np.random.default_rng(5)
    expected = [ids[int(reference.integers(len(ids)))] for _ in range(3 + 5)]
    assert pool.items + [pool._draw() for _ in range(5)] == expected


@pytest.mark.parametrize("spec, message", [
    ("data/corpus-real", "expected FOLDER=SHARE"),
    ("data/corpus-real=1.5", "between 0 and 1"),
    ("data/corpus-real=abc", "between 0 and 1"),
    ("a=0.6,b=0.5", "add up to 1 or more"),
])
def test_a_bad_mix_is_refused_with_its_item(spec, message):
    with pytest.raises(DatasetError, match=message):
        parse_mix(spec)


def test_corpora_for_another_time_base_or_head_are_refused():
    with pytest.raises(DatasetError, match="time base"):
        MixtureDataset([("a", TinyDataset(2), 0.5), ("b", TinyDataset(2, fps=25.0), 0.5)])
    with pytest.raises(DatasetError, match="template head differs"):
        MixtureDataset([("a", TinyDataset(2), 0.5), ("b", TinyDataset(2, offset=0.01), 0.5)])
