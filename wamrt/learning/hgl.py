"""Human-guided learning (Algorithm 2): merge user-corrected samples into one trajectory with REPS weights.

1. Common indices over the samples: I_cut_min = min_k I_cut,k and I_con_max = max_k I_con,k, so every
   sample's segment [I_cut_min, I_con_max] of the original contains its whole correction.
2. Segment extraction: the points of each sample between original[I_cut_min] and original[I_con_max].
3. Time alignment of the segments to a reference (Appendix A, :mod:`wamrt.learning.alignment`) and
   resampling to a common length. The paper's reference is the first sample (``reference=0``); wamrt's
   default is the best-rewarded one.
4. REPS weights p_k of the samples' rewards: eq. 5 on the whole sample trajectories (:func:`geometric_rewards`),
   or the rewards the caller gives (``rewards``: the live learner passes the ones measured on the arm).
5. Weighted sum of the aligned segments, ξ̄ = Σ_k p_k ξ_k (eq. 3).
6. Merge (eq. 4): original[:I_cut_min] ++ ξ̄ ++ original[I_con_max + 1:].

For the dual-arm task every step runs per arm (in each arm's frame) with the weights of the joint reward.
"""

from __future__ import annotations

from collections.abc import Hashable, Sequence
from dataclasses import dataclass
from typing import Unpack

import numpy as np
from numpy.typing import ArrayLike

from wamrt.sample import Sample
from wamrt.task import Task

from .alignment import AlignOptions, align
from .reps import weights as reps_weights
from .reward import evaluate


class HGLOptions(AlignOptions, total=False):
    """The keyword options of :func:`hgl` after ``epsilon`` (a caller passing them through)."""

    reference: int | None
    n_segment: int | None


@dataclass(frozen=True, eq=False)
class HGLResult:
    """The learned trajectory per arm, and what produced it."""

    trajectories: dict[str, np.ndarray]  # arm → (N, d)
    weights: np.ndarray  # REPS weights of the samples (K,)
    eta: float
    sample_rewards: np.ndarray  # (K,)
    reward: float  # eq. 5 of the learned trajectory
    success: bool
    cut_min: dict[str, int]
    con_max: dict[str, int]
    aligned: dict[str, np.ndarray]  # arm → (K, n, d) aligned segments
    reference: int  # index of the sample the segments were aligned to

    @property
    def trajectory(self) -> np.ndarray:
        """The first (for the single task: the only) arm's learned trajectory."""
        return next(iter(self.trajectories.values()))


def common_indices(samples: Sequence[Sample]) -> tuple[int, int]:
    """(I_cut_min, I_con_max) of single-arm samples (Algorithm 2)."""
    return min(s.cut for s in samples), max(s.connect for s in samples)


def merge(original: np.ndarray, segment: np.ndarray, cut_min: int, con_max: int) -> np.ndarray:
    """Eq. 4: the original up to I_cut_min, the learned segment, the original after I_con_max."""
    original = np.asarray(original, dtype=float)
    return np.concatenate([original[:cut_min], np.asarray(segment, dtype=float), original[con_max + 1 :]])


AlignMemo = dict[Hashable, np.ndarray]  # a curve's time warp (Gaussian weights) by curve, reference and options


def _memo_keys(arm: str, segments: Sequence[np.ndarray], ref: int, options: AlignOptions) -> list[Hashable]:
    """One key per segment: its arm, its points, the reference segment's points and the align options (a
    segment that is the reference gets its own key: it keeps the identity warp)."""
    reference = segments[ref]
    fixed = (arm, reference.shape, reference.tobytes(), tuple(sorted(options.items())))
    return [(fixed, i == ref, s.shape, s.tobytes()) for i, s in enumerate(segments)]


def _known(memo: AlignMemo | None, keys: list[Hashable]) -> np.ndarray | None:
    """align's ``known``: the memo's warp of each key, NaN rows for the others (None: none known)."""
    hits = [memo.get(key) for key in keys] if memo else []
    found = [h for h in hits if h is not None]
    if not found:
        return None
    blank = np.full(found[0].shape, np.nan)
    return np.array([blank if h is None else h for h in hits])


def geometric_rewards(samples: Sequence[Sample], task: Task) -> np.ndarray:
    """Eq. 5 of each sample's points (K,): the reward HGL weights by when it is given none."""
    arms = [a.arm for a in task.arms]
    return np.array([float(evaluate(task, {arm: s.arm(arm).points for arm in arms}).reward) for s in samples])


def checked_rewards(rewards: ArrayLike, k: int) -> np.ndarray:
    """*rewards* as a float array (K,), or a ValueError saying what is wrong (length, a non-finite value)."""
    try:
        r = np.array(rewards, dtype=float)  # a copy: the result's sample_rewards are its own
    except (TypeError, ValueError) as err:
        raise ValueError(f"HGL rewards are not numbers: {err}") from None
    if r.shape != (k,):
        raise ValueError(f"HGL needs one reward per sample: {k} samples, rewards of shape {r.shape}")
    bad = np.flatnonzero(~np.isfinite(r))
    if bad.size:
        listed = ", ".join(f"sample {i}: {float(r[i])!r}" for i in bad)
        raise ValueError(f"HGL rewards must be finite ({listed})")
    return r


def hgl(
    samples: Sequence[Sample],
    task: Task,
    epsilon: float = 0.5,
    reference: int | None = None,
    n_segment: int | None = None,
    rewards: ArrayLike | None = None,
    memo: AlignMemo | None = None,
    **align_options: Unpack[AlignOptions],
) -> HGLResult:
    """Algorithm 2 on ``samples`` (all corrections of the same original trajectory).

    ``reference``: index of the sample the segments are aligned to (default: the best reward). ``n_segment``:
    points of the merged segment (default: the REPS-weighted mean of the segments' lengths). ``rewards``: the
    samples' rewards (K,) for the REPS weights and the default reference, reported as ``sample_rewards``
    (default: :func:`geometric_rewards`, eq. 5 of their points); a wrong length or a non-finite value is a
    ValueError. ``memo``: the time warps found so far, per curve, reference and options (an :data:`AlignMemo`,
    filled here): a caller running HGL on growing prefixes of the same samples (Table 3) passes one, and each
    segment that is unchanged is not aligned again (:func:`~.alignment.align`'s ``known``: the same numbers with
    the compiled descent, the same to rounding with the numpy one).
    """
    if not samples:
        raise ValueError("HGL needs at least one sample")
    arms = [a.arm for a in task.arms]
    per_arm = {arm: [s.arm(arm) for s in samples] for arm in arms}
    r = geometric_rewards(samples, task) if rewards is None else checked_rewards(rewards, len(samples))
    w = reps_weights(r, epsilon)  # eq. 3: p_k ∝ exp(R_k / η)
    ref = int(np.argmax(r)) if reference is None else reference
    learned, aligned, cuts, cons = {}, {}, {}, {}
    for arm in arms:
        arm_samples = per_arm[arm]
        cut_min, con_max = common_indices(arm_samples)
        segments = [s.segment(cut_min, con_max) for s in arm_samples]
        n = n_segment or max(2, round(float(np.dot(w.p, [len(seg) for seg in segments]))))
        keys = _memo_keys(arm, segments, ref, align_options) if memo is not None else []
        al = align(segments, ref, n, known=_known(memo, keys), **align_options)  # Appendix A
        if memo is not None:  # each segment's warp, for the next prefix
            memo.update(zip(keys, al.params, strict=True))
        mean_segment = np.einsum("k,knd->nd", w.p, al.aligned)  # eq. 3: weighted sum
        original = arm_samples[ref].original
        learned[arm] = merge(original, mean_segment, cut_min, con_max)  # eq. 4
        aligned[arm], cuts[arm], cons[arm] = al.aligned, cut_min, con_max
    terms = evaluate(task, learned)
    return HGLResult(learned, w.p, float(w.eta), r, float(terms.reward), bool(terms.success), cuts, cons, aligned, ref)
