"""Stored samples for the tests that need a store with something in it."""

from __future__ import annotations

from pathlib import Path

import msgspec
import numpy as np

from wamrt.backends.user.model import corrected_sample
from wamrt.intervention.node import reward
from wamrt.learning.reward import path_length as polyline_length
from wamrt.messages import TrajectoryRecord
from wamrt.sample import Sample
from wamrt.task import SINGLE, task
from wamrt.trajectories.store import TrajectoryStore, record_from_sample


def store_samples(state_dir: Path, n: int = 5) -> list[str]:
    """*n* single-arm corrections of the practised synthetic user (seed 1), saved in the store at *state_dir*;
    their ids."""
    store = TrajectoryStore(state_dir)
    rng = np.random.default_rng(1)
    ids = []
    for _ in range(n):
        cs = corrected_sample(SINGLE, "practised", rng)["arm1"]
        guided = np.vstack([cs.original[cs.cut], cs.modified])
        s = Sample.from_correction(
            np.column_stack([cs.original, np.full(len(cs.original), 0.15)]),
            cs.cut,
            np.column_stack([guided, np.full(len(guided), 0.15)]),
            cs.connect,
        )
        rec = record_from_sample(s, source="synthetic", task="single", arm_names=["arm1"])
        store.save(rec)
        ids.append(rec.id)
    return ids


def measure(state_dir: Path, record_id: str, knocked: list[str], path_length: float | None = None) -> TrajectoryRecord:
    """Give the stored sample *record_id* the measured fields the intervention node stores after a run on the
    emulator: the tool path length (default: its points' own polyline), the bottles the scene saw *knocked*
    over, and the eq. 5 reward of the two; saved in place, returned."""
    store = TrajectoryStore(state_dir)
    rec = store.load(record_id)
    t = task(rec.task)
    if path_length is None:
        path_length = sum(float(polyline_length(np.array(a.points))) for a in rec.arms.values())
    rec = msgspec.structs.replace(
        rec, path_length=path_length, knocked=sorted(knocked), reward=reward(t, [path_length], len(knocked))
    )
    store.save(rec)
    return rec
