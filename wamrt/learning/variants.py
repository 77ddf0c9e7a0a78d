"""The two named variants every experiment runs in: ``paper`` (the algorithm as the paper writes it) and
``wamrt`` (the project's improvements), as one frozen record whose every switch can be flipped on its own.

Each field marked *switch* below is one of wamrt's changes to the paper's algorithm (docs/learning.md §9):

- ``floor``: a floor on AL's / HGAL's exploration standard deviation, added in quadrature to Σ after every
  update and to HGAL's initial Σ (docs/learning.md §2). Paper: none.
- ``unbiased``: the weighted-ML covariance normaliser Z = 1 − Σp² instead of the plain ML Z = 1 (§2). Paper:
  plain ML.
- ``reference``: HGL aligns the segments to the best-rewarded sample; the paper aligns them to the first.
- ``normalisation``: eq. 6 in wamrt's isotropic form (one centre and scale for all coordinates) instead of the
  paper's per-coordinate range form (docs/learning.md §4.2).

The rest is shared by both variants because the paper does not state it (σ0, REPS's ε for AL and HGL); both
take wamrt's values, so the two variants differ exactly in the switches. ``dataclasses.replace(WAMRT,
floor=0.0)`` is wamrt with one improvement off.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any, Literal

from numpy.typing import ArrayLike

from wamrt.sample import Sample
from wamrt.task import Task

from .al import ALConfig, ALResult, Seed, al, hgal_init
from .alignment import NORMALISATIONS, Normalisation
from .hgl import HGLOptions, HGLResult, hgl

Reference = Literal["first", "best"]
VariantName = Literal["paper", "wamrt"]
SWITCHES = ("floor", "unbiased", "reference", "normalisation")


@dataclass(frozen=True)
class Variant:
    """One way of running HGL, AL and HGAL: the paper's switches or wamrt's, and the shared constants."""

    name: str
    floor: float = 0.01  # switch: exploration std floor (m), in quadrature after every update; paper 0
    unbiased: bool = True  # switch: weighted-ML normaliser 1 − Σp²; paper plain ML (False)
    reference: Reference = "best"  # switch: HGL's alignment reference; paper "first"
    normalisation: Normalisation = "isotropic"  # switch: eq. 6's form; paper "paper" (per coordinate)
    sigma0: float = 0.05  # shared: AL's initial exploration std (m); HGAL's when the samples give no spread
    epsilon: float = 0.75  # shared: AL's / HGAL's REPS KL bound
    hgl_epsilon: float = 0.5  # shared: HGL's REPS KL bound

    def __post_init__(self) -> None:
        if self.reference not in ("first", "best"):
            raise ValueError(f"unknown alignment reference {self.reference!r} (known: first, best)")
        if self.normalisation not in NORMALISATIONS:
            raise ValueError(f"unknown normalisation {self.normalisation!r} (known: {', '.join(NORMALISATIONS)})")
        if self.floor < 0 or self.sigma0 <= 0 or self.epsilon <= 0 or self.hgl_epsilon <= 0:
            raise ValueError(f"variant {self.name!r}: floor must be ≥ 0 and σ0, ε > 0")

    def al_config(self, rollouts: int = 20, updates: int = 100) -> ALConfig:
        """AL's settings in this variant."""
        return ALConfig(
            rollouts=rollouts,
            updates=updates,
            sigma0=self.sigma0,
            epsilon=self.epsilon,
            floor=self.floor,
            unbiased=self.unbiased,
        )

    def hgl_options(self) -> HGLOptions:
        """The keyword options of :func:`~wamrt.learning.hgl.hgl` after ε in this variant."""
        return {"reference": 0 if self.reference == "first" else None, "normalisation": self.normalisation}

    def hgl(self, samples: Sequence[Sample], task: Task, rewards: ArrayLike | None = None) -> HGLResult:
        """HGL (Algorithm 2) in this variant (*rewards*: the samples' own, default their eq. 5)."""
        return hgl(samples, task, self.hgl_epsilon, rewards=rewards, **self.hgl_options())

    def hgal(
        self,
        task: Task,
        samples: Sequence[Sample],
        rollouts: int = 20,
        updates: int = 100,
        rng: Seed = None,
        sims: int = 1,
        first: HGLResult | None = None,
    ) -> tuple[HGLResult, ALResult]:
        """HGAL in this variant: HGL (or *first*, its result), then AL from :func:`~wamrt.learning.al.hgal_init`."""
        first = self.hgl(samples, task) if first is None else first
        config = self.al_config(rollouts, updates)
        mean, cov = hgal_init(task, samples, first, config)
        return first, al(task, config, rng, sims, mean, cov)

    def describe(self) -> dict[str, Any]:
        """The settings as JSON, with the switches that differ from the paper's listed."""
        return {**asdict(self), "differs_from_paper": [s for s in SWITCHES if getattr(self, s) != getattr(PAPER, s)]}


PAPER = Variant("paper", floor=0.0, unbiased=False, reference="first", normalisation="paper")
WAMRT = Variant("wamrt")
VARIANTS: dict[str, Variant] = {"paper": PAPER, "wamrt": WAMRT}


def variant(name: str) -> Variant:
    """A named variant, ``paper`` or ``wamrt``."""
    try:
        return VARIANTS[name]
    except KeyError:
        raise KeyError(f"unknown variant {name!r} (known: {', '.join(VARIANTS)})") from None


def variants(which: str) -> list[Variant]:
    """``paper``, ``wamrt`` or ``both`` (paper first)."""
    return list(VARIANTS.values()) if which == "both" else [variant(which)]
