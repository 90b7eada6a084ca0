"""Supervised samples of a variant: prompt inputs, the two images of a frame, the answer text."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from ..deliberation import label_episodes
from ..deliberation.labelling import Labels
from ..prompting import serialize_answer
from ..variants import Variant, get_variant
from .sampling import SamplingResult, select_samples


@dataclass(frozen=True)
class Sample:
    episode_index: int  # into the episode list the samples were built from
    episode_id: str
    t: int  # frame whose front/down images the prompt shows
    instruction: str
    prior: str
    corridor_state: str | None  # None for variants without the corridor
    answer: str


@dataclass
class SampleSet:
    samples: list[Sample]
    labels: Labels
    selection: SamplingResult
    variant: Variant
    excluded: dict[str, int] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.samples)

    def report(self) -> dict:
        return {
            "variant": self.variant.name, "labelled": len(self.labels), "excluded": dict(self.excluded),
            "kept": int(self.labels.kept.sum()), "samples": len(self.samples), "sampling": self.selection.as_dict(),
        }


def exclusion_counts(labels: Labels) -> dict[str, int]:
    names = labels.names("excluded")
    return {k: int(sum(1 for n in names if n == k)) for k in ("unassigned", "corridor_incompatible")}


def build_samples(episodes: Sequence, variant: "str | Variant | None" = None, preset="paper", overrides=None,
                  seed: int = 42, decimals: int = 4, labels: Labels | None = None) -> SampleSet:
    """Label, exclude, rebalance (if the variant samples) and serialise the answers."""
    var = get_variant(variant)
    labels = labels if labels is not None else label_episodes(episodes, preset, var, overrides)
    selection = select_samples(labels, var, seed=seed)
    samples = samples_at(labels, selection.indices, episodes, var, decimals)
    return SampleSet(samples, labels, selection, var, exclusion_counts(labels))


def samples_at(labels: Labels, rows, episodes: Sequence, variant: Variant, decimals: int = 4) -> list[Sample]:
    """The samples of some label rows (no exclusion, no rebalancing): the variant's answer JSON
    and its prompt inputs. One serialisation for the expert set and for DAgger's relabelled states."""
    dirs, corr, acts, diags = (labels.names(c) for c in ("target_direction", "corridor_state", "action", "diagnosis"))
    samples = []
    for i in np.asarray(rows, dtype=np.int64).tolist():
        e = int(labels.episode_index[i])
        ep = episodes[e]
        answer = serialize_answer(dirs[i], diags[i], acts[i], bool(labels.stop[i]), labels.waypoints_body[i], variant,
                                  decimals=decimals)
        samples.append(Sample(e, ep.id, int(labels.t[i]), ep.instruction, ep.prior,
                              corr[i] if variant.corridor else None, answer))
    return samples


def label_counts(labels: Labels, mask: np.ndarray | None = None) -> dict[str, dict[str, int]]:
    """Class counts of every label column (None counted as 'none')."""
    from .. import vocab

    idx = np.arange(len(labels)) if mask is None else np.flatnonzero(mask)
    out = {}
    for col, names in (("corridor_state", vocab.CORRIDOR_STATES), ("target_direction", vocab.DIRECTIONS),
                       ("action", vocab.ACTIONS), ("diagnosis", vocab.DIAGNOSES)):
        codes = getattr(labels, col)[idx]
        out[col] = {n: int(np.sum(codes == i)) for i, n in enumerate(names)}
        out[col]["none"] = int(np.sum(codes < 0))
    out["stop"] = {"yes": int(labels.stop[idx].sum()), "no": int((~labels.stop[idx]).sum())}
    return out
