"""Labelled samples of a variant as a LightningDataModule (train / held-out val slice of train)."""
from __future__ import annotations

import sys
from dataclasses import dataclass
from typing import Sequence

import lightning as L
import numpy as np
from torch.utils.data import DataLoader, Dataset

from ..data.samples import Sample, SampleSet, build_samples
from ..data.spawnarea import DEFAULT_MAX_TARGET_MATCH_M
from ..data.uav_vln_fov import load_episodes, load_frame_images
from ..prompting import build_messages
from ..variants import Variant


def sample_messages(sample: Sample, variant: Variant, answer: str | None = None) -> list[dict]:
    """The conversation of one sample: the same builder the policy uses at evaluation."""
    return build_messages(sample.instruction, sample.prior, sample.corridor_state, variant, answer=answer)


_PREFETCH: dict = {}  # (episodes, image_size) for the forked prefetch workers


def _views(episodes, size: int, key: tuple[int, int]) -> list:
    from .loading import resize_views

    return resize_views(load_frame_images(episodes[key[0]], key[1]), size)


def _store_counted(fn, key):
    """(key, fn(key), what the render store did for it: {"loaded": n, "rendered": n}, empty without a store)."""
    from ..sim.render_store import active_render_store

    store = active_render_store()
    before = dict(store.counts) if store is not None else None
    value = fn(key)
    return key, value, {k: store.counts[k] - before[k] for k in before} if store is not None else {}


def _prefetch_job(key):
    return _store_counted(lambda k: _views(_PREFETCH["episodes"], _PREFETCH["image_size"], k), key)


def _grounding(episodes, size: int, block: int, key: tuple[int, int]):
    from .finetune_grounding import frame_grounding

    return frame_grounding(episodes[key[0]], key[1], size, block)


def _grounding_job(key):
    return _store_counted(lambda k: _grounding(_PREFETCH["episodes"], _PREFETCH["image_size"], _PREFETCH["block"], k),
                          key)


class SampleDataset(Dataset):
    """Encodes (messages, front/down images, answer) on access.

    The views are cached once loaded (rendered or read). The text part of an encoding (ids,
    masks, labels, image grids) is cached too: it never changes across epochs, so a later
    epoch only recomputes `pixel_values` from the cached views (the processor's image step,
    tested equal to a fresh encoding). :meth:`prefetch` loads every view up front in
    parallel processes, so training does not wait on the renderer.

    `grounding_block` > 0 (train.grounding): each example also carries its views' grounding
    labels (:func:`dbfly.model.finetune_grounding.frame_grounding`, merged tokens of that many
    pixels), cached and prefetched like the views."""

    def __init__(self, samples: Sequence[Sample], episodes: Sequence, processor, variant: Variant,
                 image_size: "int | None", max_length: int | None = None, cache_images: bool = True,
                 cache_text: bool = True, grounding_block: int = 0, mirror: float = 0.0, mirror_seed: int = 0,
                 decimals: int = 4):
        from ..data.mirror import check_mirror

        self.samples, self.episodes, self.processor = list(samples), episodes, processor
        self.variant, self.max_length = variant, max_length
        self.image_size = None if image_size is None else int(image_size)  # None: views unresized
        self._cache: dict = {} if cache_images else None
        self._text: dict = {} if cache_text else None
        self.grounding_block = int(grounding_block)
        if self.grounding_block and self.image_size is None:
            raise ValueError("train.grounding needs a fixed view size (model.image_size) for its token labels")
        self._ground: dict = {}
        # train.mirror: each access shows the mirrored sample with this probability (data/mirror.py);
        # accesses are counted per sample, so the draw is the same whatever the shuffle order
        self.mirror, self.mirror_seed, self.decimals = check_mirror(mirror), int(mirror_seed), int(decimals)
        self._access: dict[int, int] = {}
        self._mirrored: dict = {}  # sample position -> its mirrored Sample (and text encoding)
        self.mirror_counts = {"accesses": 0, "mirrored": 0}

    def __len__(self) -> int:
        return len(self.samples)

    def images(self, s: Sample):
        key = (s.episode_index, s.t)
        if self._cache is not None and key in self._cache:
            return self._cache[key]
        ims = _views(self.episodes, self.image_size, key)
        if self._cache is not None:
            self._cache[key] = ims
        return ims

    def extended(self, samples: Sequence[Sample], episodes: Sequence) -> "SampleDataset":
        """A dataset of ``samples`` over ``episodes`` that start with this one's (DAgger's
        aggregate): it shares the caches, whose keys (episode index, t) and sample positions
        stay valid for that common prefix."""
        n, m = len(self.samples), len(self.episodes)
        same_episodes = len(episodes) >= m and all(a is b for a, b in zip(episodes, self.episodes))
        if not same_episodes or list(samples[:n]) != self.samples:
            raise ValueError("an extended dataset must start with this dataset's samples and episodes")
        ds = SampleDataset(samples, episodes, self.processor, self.variant, self.image_size, self.max_length,
                           cache_images=self._cache is not None, cache_text=self._text is not None,
                           grounding_block=self.grounding_block, mirror=self.mirror, mirror_seed=self.mirror_seed,
                           decimals=self.decimals)
        ds._cache, ds._text, ds._ground = self._cache, self._text, self._ground
        ds._access, ds._mirrored, ds.mirror_counts = self._access, self._mirrored, self.mirror_counts
        return ds

    def grounding_of(self, key: tuple[int, int]):
        """(token labels, target distribution) of state `key` (episode index, t), cached."""
        if key not in self._ground:
            self._ground[key] = _grounding(self.episodes, self.image_size, self.grounding_block, key)
        return self._ground[key]

    def prefetch(self, workers: int = 1) -> dict:
        """Load every sample's views into the cache (`workers` forked processes; one process
        where fork is unavailable); returns counts, seconds and the processes used, for the
        run's report."""
        import time

        if self._cache is None:
            return {"views": 0, "seconds": 0.0, "workers": 0, "workers_asked": int(workers)}
        t0 = time.perf_counter()
        wanted = {(s.episode_index, s.t) for s in self.samples}
        # (pool job, the same in this process, its cache, the keys it lacks): the views, then the grounding labels
        jobs = [(_prefetch_job, lambda k: _views(self.episodes, self.image_size, k), self._cache,
                 sorted(wanted - set(self._cache)))]
        if self.grounding_block:
            jobs.append((_grounding_job, self.grounding_of, self._ground, sorted(wanted - set(self._ground))))
        parallel = workers > 1 and len(wanted) > 1 and sys.platform == "linux"
        store: dict = {}  # the render store's loads and renders, summed over the processes
        for job, serial, cache, keys in jobs:
            if parallel and len(keys) > 1:
                from ..workers import fork_pool

                _PREFETCH.update(episodes=self.episodes, image_size=self.image_size, block=self.grounding_block)
                try:
                    with fork_pool(int(workers)) as pool:
                        results = list(pool.imap_unordered(job, keys, chunksize=32))
                finally:
                    _PREFETCH.clear()
            else:
                results = [_store_counted(serial, key) for key in keys]
            for key, value, counted in results:
                cache[key] = value
                for k, n in counted.items():
                    store[k] = store.get(k, 0) + n
        out = {"views": len(jobs[0][3]), "seconds": round(time.perf_counter() - t0, 2),
               "workers": int(workers) if parallel else 1, "workers_asked": int(workers)}
        if store:
            out["render_store"] = store
        if self.grounding_block:
            from .finetune_grounding import target_in_view

            out["grounding"] = {"labelled": len(jobs[1][3]), **target_in_view(self._ground[k][1] for k in sorted(wanted))}
        return out

    def _draw_mirror(self, i: int) -> bool:
        from ..data.mirror import mirror_draw

        k = self._access.get(i, 0)
        self._access[i] = k + 1
        m = mirror_draw(self.mirror_seed, i, k, self.mirror)
        self.mirror_counts["accesses"] += 1
        self.mirror_counts["mirrored"] += int(m)
        return m

    def __getitem__(self, i: int) -> dict:
        from ..data.mirror import mirror_grounding, mirror_sample, mirror_views
        from .encoding import encode_example, image_inputs

        s = self.samples[i]
        mirrored = self._draw_mirror(i) if self.mirror > 0 else False
        views = self.images(s)
        if mirrored:
            views = mirror_views(views)
            if i not in self._mirrored:
                self._mirrored[i] = {"sample": mirror_sample(s, self.variant, self.decimals)}
            shown = self._mirrored[i]["sample"]
            texts, key = (self._mirrored[i] if self._text is not None else None), "text"
        else:
            texts, key, shown = self._text, i, s
        if texts is not None and key in texts:
            ex = dict(texts[key])
            ex.update(image_inputs(self.processor, views, expect_grid=ex["image_grid_thw"]))
        else:
            ex = encode_example(self.processor, sample_messages(shown, self.variant, shown.answer), views, train=True,
                                max_length=self.max_length)
            if texts is not None:
                texts[key] = {k: v for k, v in ex.items() if k != "pixel_values"}
        if self.grounding_block:
            import torch

            labels, dist = self.grounding_of((s.episode_index, s.t))
            if mirrored:
                labels, dist = mirror_grounding(labels, dist)
            ex["token_labels"], ex["target_dist"] = torch.from_numpy(labels), torch.from_numpy(dist)
        return ex


@dataclass
class SplitPlan:
    train: list[int]
    val: list[int]


def split_by_episode(sample_set: SampleSet, val_fraction: float, seed: int) -> SplitPlan:
    """Held-out validation slice of train: whole episodes, so no frame leaks across."""
    ep_ids = sorted({s.episode_id for s in sample_set.samples})
    rng = np.random.default_rng(seed)
    n_val = int(round(val_fraction * len(ep_ids))) if val_fraction > 0 else 0
    val_eps = set(rng.choice(ep_ids, size=n_val, replace=False).tolist()) if n_val else set()
    train = [i for i, s in enumerate(sample_set.samples) if s.episode_id not in val_eps]
    val = [i for i, s in enumerate(sample_set.samples) if s.episode_id in val_eps]
    return SplitPlan(train, val)


def check_train_size(loaded: int, expected: int | None, data_root) -> None:
    """A job measured on one benchmark's train split (data.expect_train_episodes) refuses any other."""
    if expected is not None and loaded != int(expected):
        raise ValueError(f"data.expect_train_episodes={int(expected)} but the train split of {data_root} has "
                         f"{loaded} episodes: this job is measured on another benchmark (see its job config)")


class DBFlyDataModule(L.LightningDataModule):
    def __init__(self, data_root: str, variant: Variant, processor, pad_token_id: int, image_size: int,
                 preset: str = "paper", overrides: dict | None = None, seed: int = 42, batch_size: int = 1,
                 val_fraction: float = 0.05, max_train_samples: int | None = None, max_val_samples: int | None = 64,
                 num_workers: int = 0, skip_invalid: bool = False, meta_dir=None, max_length: int | None = None,
                 decimals: int = 4, prefetch_workers: int = 0,
                 max_target_match_m: float | None = DEFAULT_MAX_TARGET_MATCH_M, sampling_seed: int | None = None,
                 grounding_block: int = 0, expect_train_episodes: int | None = None, prior_dropout: float = 0.0,
                 mirror: float = 0.0):
        super().__init__()
        from ..data.mirror import check_mirror
        from ..data.prior_dropout import check_prior_dropout

        self.mirror = check_mirror(mirror)  # train.mirror: training accesses only
        if self.mirror > 0 and int(num_workers) > 0:  # the per-sample access counts live in the one process
            raise ValueError(f"train.mirror={mirror} needs train.num_workers=0 (got {num_workers}): the mirror's draws "
                             f"count each sample's accesses in the main process")

        self.prior_dropout = check_prior_dropout(prior_dropout)  # train.prior_dropout: training prompts only
        self.expect_train_episodes = expect_train_episodes  # data.expect_train_episodes: None = any train split
        self.grounding_block = int(grounding_block)  # > 0: examples carry grounding labels (train.grounding)
        # seed: the training's (shuffle order); sampling_seed: the data's (rebalancing, validation slice,
        # caps), the same across training seeds (data.sampling_seed); None: the training seed
        self.kw = dict(data_root=data_root, preset=preset, overrides=overrides or {}, seed=seed,
                       sampling_seed=seed if sampling_seed is None else int(sampling_seed),
                       skip_invalid=skip_invalid, meta_dir=meta_dir, decimals=decimals,
                       max_target_match_m=max_target_match_m)
        self.variant, self.processor, self.pad_token_id, self.image_size = variant, processor, pad_token_id, image_size
        self.batch_size, self.val_fraction, self.num_workers = int(batch_size), float(val_fraction), int(num_workers)
        self.max_train_samples, self.max_val_samples, self.max_length = max_train_samples, max_val_samples, max_length
        self.prefetch_workers = int(prefetch_workers)  # 0: views load on first access
        self.report: dict = {}

    def setup(self, stage: str | None = None) -> None:
        if hasattr(self, "train_set"):
            return
        k = self.kw
        eps = load_episodes(k["data_root"], "train", skip_invalid=k["skip_invalid"], meta_dir=k["meta_dir"],
                            max_target_match_m=k["max_target_match_m"])
        check_train_size(len(eps), self.expect_train_episodes, k["data_root"])
        ss = build_samples(eps, self.variant, k["preset"], k["overrides"], seed=k["sampling_seed"], decimals=k["decimals"])
        plan = split_by_episode(ss, self.val_fraction, k["sampling_seed"])
        rng = np.random.default_rng(k["sampling_seed"])
        train, val = plan.train, plan.val
        capped = {}
        if self.max_train_samples and len(train) > self.max_train_samples:  # counted, never silent
            capped["train"] = len(train) - int(self.max_train_samples)
            train = sorted(rng.choice(train, size=int(self.max_train_samples), replace=False).tolist())
        if self.max_val_samples and len(val) > self.max_val_samples:
            capped["val"] = len(val) - int(self.max_val_samples)
            val = sorted(rng.choice(val, size=int(self.max_val_samples), replace=False).tolist())
        self.sample_set = ss
        train_samples = [ss.samples[i] for i in train]
        if self.prior_dropout:  # a share of the training prompts show another prior (validation keeps the true one)
            from ..data.prior_dropout import drop_priors

            train_samples, dropped = drop_priors(train_samples, self.prior_dropout, k["sampling_seed"])
        self.train_set = SampleDataset(train_samples, eps, self.processor, self.variant,
                                       self.image_size, self.max_length, grounding_block=self.grounding_block,
                                       mirror=self.mirror, mirror_seed=k["seed"], decimals=k["decimals"])
        self.val_set = SampleDataset([ss.samples[i] for i in val], eps, self.processor, self.variant,
                                     self.image_size, self.max_length, grounding_block=self.grounding_block)
        self.val_episode_ids = sorted({ss.samples[i].episode_id for i in plan.val})
        self.report = dict(ss.report(), train_samples=len(train), val_samples=len(val), capped=capped,
                           val_episodes=self.val_episode_ids, load_report=eps.report.as_dict())
        if self.prior_dropout:
            self.report["prior_dropout"] = dropped
        if self.prefetch_workers > 0:  # every view in memory before the first step (CPU-sized runs)
            self.report["prefetch"] = {"train": self.train_set.prefetch(self.prefetch_workers),
                                       "val": self.val_set.prefetch(self.prefetch_workers)}

    def _loader(self, ds, shuffle: bool):
        from .dense_grounding import DenseCollator
        from .encoding import Collator

        collate = Collator(self.pad_token_id, padding_side="right")
        return DataLoader(ds, batch_size=self.batch_size, shuffle=shuffle, num_workers=self.num_workers,
                          collate_fn=DenseCollator(collate) if self.grounding_block else collate,
                          generator=__import__("torch").Generator().manual_seed(self.kw["seed"]) if shuffle else None,
                          persistent_workers=self.num_workers > 0,
                          # fork: the dataset holds the processor and the episodes, cheap to inherit
                          multiprocessing_context="fork" if self.num_workers > 0 and sys.platform == "linux" else None)

    def train_dataloader(self):
        return self._loader(self.train_set, True)

    def val_dataloader(self):
        return self._loader(self.val_set, False) if len(self.val_set) else []
