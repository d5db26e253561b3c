"""Training/validation DataLoaders with reproducible shuffling and augmentation.

Every epoch is a pure function of (seed, epoch): the sampler shuffles with a generator seeded by
(seed, epoch) and hands each worker (epoch, index) pairs; the worker seeds its RNGs from
(seed, epoch, index) before loading the sample. So results do not depend on the number of
workers, and a run resumed at an epoch boundary repeats exactly what an uninterrupted run does.
"""

from __future__ import annotations

import random
from collections.abc import Iterator, Mapping, Sequence

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, DistributedSampler, Sampler

from deploy.preprocess import image_hw
from lumenseg.data.augment import make_augmenter
from lumenseg.data.dataset import SequenceDataset
from lumenseg.data.format import DatasetInfo

from .distributed import DistInfo


def mix_seed(*parts: int) -> int:
    """A 31-bit seed from integers (stable across processes and Python runs)."""
    return int(np.random.SeedSequence([int(p) & 0xFFFFFFFF for p in parts]).generate_state(1)[0]
               & 0x7FFFFFFF)


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


class SeededSamples(Dataset):
    """Wrap a dataset so that item ``(epoch, i)`` is drawn with RNGs seeded from (seed, epoch, i)."""

    def __init__(self, base: Dataset, seed: int) -> None:
        self.base = base
        self.seed = int(seed)

    def __len__(self) -> int:
        return len(self.base)  # type: ignore[arg-type]

    def __getitem__(self, key: tuple[int, int]) -> dict:
        epoch, i = key
        seed_everything(mix_seed(self.seed, epoch, i))
        return self.base[i]


class EpochSampler(Sampler):
    """Yield (epoch, index) pairs: a (seed, epoch)-shuffled shard for this rank."""

    def __init__(self, n: int, seed: int, info: DistInfo, shuffle: bool = True) -> None:
        self.n = n
        self.info = info
        self.shuffle = shuffle
        self.epoch = 0
        self.sampler = DistributedSampler(
            range(n), num_replicas=info.world_size, rank=info.rank, shuffle=shuffle,
            seed=int(seed), drop_last=False,
        ) if shuffle else None

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)
        if self.sampler is not None:
            self.sampler.set_epoch(self.epoch)

    def __iter__(self) -> Iterator[tuple[int, int]]:
        if self.sampler is not None:
            idx = list(self.sampler)
        else:  # validation: a plain shard without padding, so every frame counts once
            idx = list(range(self.info.rank, self.n, self.info.world_size))
        return iter([(self.epoch, i) for i in idx])

    def __len__(self) -> int:
        if self.sampler is not None:
            return len(self.sampler)
        return len(range(self.info.rank, self.n, self.info.world_size))


def _loader(ds: Dataset, sampler: EpochSampler, batch_size: int, workers: int,
            pin: bool, drop_last: bool) -> DataLoader:
    return DataLoader(
        ds, batch_size=batch_size, sampler=sampler, num_workers=workers, pin_memory=pin,
        drop_last=drop_last, persistent_workers=workers > 0,
    )


def make_loaders(
    ds_info: DatasetInfo,
    train_items: Sequence[tuple[str, int]],
    val_items: Sequence[tuple[str, int]],
    cfg_data: Mapping,
    batch_size: int,
    seed: int,
    info: DistInfo,
    pin_memory: bool = False,
) -> tuple[DataLoader | None, DataLoader, EpochSampler | None]:
    """(train loader or None when no train items, val loader, the train sampler for set_epoch)."""
    size = image_hw(cfg_data["image_size"], "data.image_size")
    n_frames = int(cfg_data["n_frames"])
    workers = int(cfg_data["workers"])
    cache = bool(cfg_data["cache"])
    soft = str(cfg_data.get("mask_resize", "nearest"))  # older run configs have no key
    val_ds = SequenceDataset(ds_info.cases, n_frames, size, None, list(val_items), cache=cache,
                             mask_resize=soft)
    val_sampler = EpochSampler(len(val_ds), seed, info, shuffle=False)
    val = _loader(SeededSamples(val_ds, seed), val_sampler, batch_size, workers, pin_memory, False)
    if not train_items:
        return None, val, None
    aug = make_augmenter(cfg_data.get("augment"), n_frames)
    train_ds = SequenceDataset(ds_info.cases, n_frames, size, aug, list(train_items), cache=cache,
                               mask_resize=soft)
    sampler = EpochSampler(len(train_ds), seed, info, shuffle=True)
    # drop a last batch of 1 (BatchNorm cannot train on a single image)
    drop_last = len(sampler) % batch_size == 1
    train = _loader(SeededSamples(train_ds, seed), sampler, batch_size, workers, pin_memory,
                    drop_last)
    return train, val, sampler
