"""Preference data for the action verifier: candidate actions around an expert action, graded by
normalised RMSE, and (winner, loser) pairs.

For each (observation, instruction, expert action) we sample candidates, from a policy when one
is given, else around the expert with noise at several scales, and compute
e = sqrt(mean(((a - a*) / (high - low))^2)). Pairs (w, l) have e_w < e_l - min_gap; the errors
are kept so the graded Bradley-Terry loss can ask the reward gap to match the error gap.

File format (`.npz`, written by `PreferenceData.save`): `images` (S,H,W,3) uint8,
`instructions` (S,) str, `experts` (S,D), `candidates` (S,K,D), `errors` (S,K), `pairs` (P,3)
int rows (sample, winner, loser), `low`/`high` (D,); optionally `episodes` (S,) int (the split then
holds out whole episodes), `sources` (S,K) int (0: policy sample, 1: around the expert) and
`reasoning` (S,K) str (the trace a policy sample was drawn under), `wrist` (S,H,W,3) uint8 and
`states` (S,8) float (the rest of what the policy saw, so that a verifier reading the whole
observation can be scored offline). A demo file with only `images`,
`instructions` and `actions` is turned into preferences by `synthesize_preferences`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

Sampler = Callable[[int, int, np.random.Generator], np.ndarray]
"""(sample index, n, rng) -> (n, D) candidate actions from a policy."""


def normalized_rmse(actions: np.ndarray, expert: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """Per-candidate RMSE to the expert, each dimension scaled by its range -> (K,)."""
    span = np.maximum(np.asarray(high, np.float64) - np.asarray(low, np.float64), 1e-8)
    diff = (np.asarray(actions, np.float64) - np.asarray(expert, np.float64)) / span
    return np.sqrt(np.mean(diff.reshape(diff.shape[0], -1) ** 2, axis=1))


def candidates_around(
    expert: np.ndarray, n: int, rng: np.random.Generator, low: np.ndarray, high: np.ndarray,
    scales: tuple[float, ...] = (0.02, 0.1, 0.3),
) -> np.ndarray:
    """`n` actions: Gaussian noise of a range-relative scale drawn from `scales`, clipped."""
    span = np.asarray(high, np.float64) - np.asarray(low, np.float64)
    scale = rng.choice(np.asarray(scales), size=(n, 1))
    out = np.asarray(expert, np.float64)[None] + rng.normal(size=(n, expert.shape[-1])) * scale * span
    return np.clip(out, low, high)


def make_pairs(errors: np.ndarray, rng: np.random.Generator, min_gap: float = 0.01, max_pairs: int = 16) -> np.ndarray:
    """(winner, loser) index pairs of one sample's candidates -> (P, 2)."""
    k = len(errors)
    i, j = np.triu_indices(k, 1)
    keep = np.abs(errors[i] - errors[j]) > min_gap
    i, j = i[keep], j[keep]
    w = np.where(errors[i] < errors[j], i, j)
    lo = np.where(errors[i] < errors[j], j, i)
    pairs = np.stack([w, lo], axis=1)
    if len(pairs) > max_pairs:
        pairs = pairs[rng.choice(len(pairs), size=max_pairs, replace=False)]
    return pairs.astype(np.int64)


@dataclass
class PreferenceData:
    """Graded preference pairs over candidate actions (see the module docstring)."""

    images: np.ndarray
    instructions: np.ndarray
    experts: np.ndarray
    candidates: np.ndarray
    errors: np.ndarray
    pairs: np.ndarray
    low: np.ndarray
    high: np.ndarray
    episodes: np.ndarray | None = None
    sources: np.ndarray | None = None
    reasoning: np.ndarray | None = None
    wrist: np.ndarray | None = None
    states: np.ndarray | None = None

    def save(self, path: str | Path) -> Path:
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        arrays = {k: getattr(self, k) for k in self.__dataclass_fields__ if getattr(self, k) is not None}
        np.savez_compressed(p, **arrays)
        return p

    @classmethod
    def load(cls, path: str | Path) -> PreferenceData:
        with np.load(path, allow_pickle=False) as z:
            return cls(**{k: z[k] for k in cls.__dataclass_fields__ if k in z.files})

    @classmethod
    def concat(cls, parts: list[PreferenceData]) -> PreferenceData:
        """One dataset from several (same action bounds and candidates per sample); pair indices
        and episode ids are offset so that they stay distinct."""
        if not parts or any(len(p.images) == 0 for p in parts):
            raise ValueError("concat needs at least one part, and no empty part")
        if len(parts) == 1:
            return parts[0]
        first = parts[0]
        for k, p in enumerate(parts[1:], 1):
            if not (np.allclose(p.low, first.low) and np.allclose(p.high, first.high)):
                raise ValueError(f"part {k}: action bounds {p.low}..{p.high} differ from part 0's {first.low}..{first.high}")
            if p.candidates.shape[1:] != first.candidates.shape[1:] or p.images.shape[1:] != first.images.shape[1:]:
                raise ValueError(f"part {k}: candidates {p.candidates.shape[1:]} / images {p.images.shape[1:]} differ "
                                 f"from part 0's {first.candidates.shape[1:]} / {first.images.shape[1:]}")
        pairs, episodes, n, e0 = [], [], 0, 0
        for p in parts:
            pr = p.pairs.copy()
            pr[:, 0] += n
            pairs.append(pr)
            ep = np.arange(len(p.images)) if p.episodes is None else np.asarray(p.episodes)
            _, ep = np.unique(ep, return_inverse=True)
            episodes.append(ep + e0)
            n, e0 = n + len(p.images), e0 + int(ep.max()) + 1
        optional: dict[str, np.ndarray] = {}
        if any(p.sources is not None for p in parts):  # unknown sources count as policy samples (0), as alone
            optional["sources"] = np.concatenate([np.zeros(p.errors.shape, np.int64) if p.sources is None
                                                  else np.asarray(p.sources, np.int64) for p in parts])
        if any(p.reasoning is not None for p in parts):
            optional["reasoning"] = np.concatenate([np.full(p.errors.shape, "") if p.reasoning is None
                                                    else np.asarray(p.reasoning, dtype=str) for p in parts])
        for key in ("wrist", "states"):  # the rest of the observation, kept when every part has it
            if all(getattr(p, key) is not None for p in parts):
                optional[key] = np.concatenate([getattr(p, key) for p in parts])
        return cls(
            images=np.concatenate([p.images for p in parts]), instructions=np.concatenate([p.instructions for p in parts]),
            experts=np.concatenate([p.experts for p in parts]), candidates=np.concatenate([p.candidates for p in parts]),
            errors=np.concatenate([p.errors for p in parts]), pairs=np.concatenate(pairs), low=first.low,
            high=first.high, episodes=np.concatenate(episodes), **optional,
        )

    def subset(self, samples: np.ndarray) -> PreferenceData:
        """The data of the given sample indices (sorted), their pairs renumbered."""
        idx = np.sort(np.asarray(samples, np.int64))
        keep = np.isin(self.pairs[:, 0], idx)
        pairs = self.pairs[keep].copy()
        pairs[:, 0] = np.searchsorted(idx, pairs[:, 0])
        per_sample = {k: getattr(self, k)[idx] for k in self.__dataclass_fields__
                      if k not in ("pairs", "low", "high") and getattr(self, k) is not None}
        return PreferenceData(pairs=pairs, low=self.low, high=self.high, **per_sample)

    def pair_accuracy(self, scores: np.ndarray) -> tuple[float, float]:
        """(share of all graded pairs, share of pairs of two policy samples) that `scores` (S, K)
        order right, ties counting half; the second is over all pairs when `sources` is unknown."""
        s, w, lo = self.pairs.T
        hits = (np.sign(scores[s, w] - scores[s, lo]) + 1) / 2
        policy = self.policy_pairs()
        return float(hits.mean()), float(hits[policy].mean()) if policy.any() else float("nan")

    def policy_pairs(self) -> np.ndarray:
        """(P,) bool: the pairs between two policy samples (all of them when `sources` is unknown)."""
        if self.sources is None:
            return np.ones(len(self.pairs), bool)
        s, w, lo = self.pairs.T
        return (self.sources[s, w] == 0) & (self.sources[s, lo] == 0)

    def held_out_samples(self, val_fraction: float, rng: np.random.Generator) -> np.ndarray:
        """Sample indices held out: whole episodes when `episodes` is set, else single samples."""
        groups = np.arange(len(self.images)) if self.episodes is None else np.asarray(self.episodes)
        ids = rng.permutation(np.unique(groups))
        n_val = round(val_fraction * len(ids))
        return np.flatnonzero(np.isin(groups, ids[:n_val]))

    def split(self, val_fraction: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Pair indices (train, val), split by sample (by episode when known) so held-out pairs
        show unseen observations."""
        val = np.isin(self.pairs[:, 0], self.held_out_samples(val_fraction, rng))
        return np.flatnonzero(~val), np.flatnonzero(val)


def synthesize_preferences(
    images: np.ndarray, instructions: np.ndarray, experts: np.ndarray, rng: np.random.Generator,
    low: np.ndarray, high: np.ndarray, n_candidates: int = 8, sampler: Sampler | None = None,
    min_gap: float = 0.01, max_pairs: int = 16,
) -> PreferenceData:
    """Candidates (from `sampler`, or around each expert), their errors and graded pairs."""
    low, high = np.asarray(low, np.float64), np.asarray(high, np.float64)
    cands, errs, pairs = [], [], []
    for s, expert in enumerate(np.asarray(experts, np.float64)):
        c = sampler(s, n_candidates, rng) if sampler else candidates_around(expert, n_candidates, rng, low, high)
        e = normalized_rmse(c, expert, low, high)
        cands.append(c)
        errs.append(e)
        p = make_pairs(e, rng, min_gap, max_pairs)
        pairs.append(np.concatenate([np.full((len(p), 1), s), p], axis=1))
    return PreferenceData(
        images=np.asarray(images, np.uint8), instructions=np.asarray(instructions, dtype=str),
        experts=np.asarray(experts, np.float64), candidates=np.stack(cands), errors=np.stack(errs),
        pairs=np.concatenate(pairs).astype(np.int64), low=low, high=high,
    )


def load_preferences(path: str | Path, rng: np.random.Generator, low: np.ndarray | None = None,
                     high: np.ndarray | None = None, n_candidates: int = 8) -> PreferenceData:
    """A preference file as is, or a demo file (`images`, `instructions`, `actions`) synthesised."""
    with np.load(path, allow_pickle=False) as z:
        keys = set(z.files)
        if "pairs" in keys:
            return PreferenceData.load(path)
        missing = {"images", "instructions", "actions"} - keys
        if missing:
            raise ValueError(f"{path}: a demo file needs arrays images, instructions, actions (missing {sorted(missing)})")
        actions = z["actions"].astype(np.float64)
        lo = np.asarray(low if low is not None else actions.min(0), np.float64)
        hi = np.asarray(high if high is not None else actions.max(0), np.float64)
        return synthesize_preferences(z["images"], z["instructions"], actions, rng, lo, hi, n_candidates)
