"""The live learner weights each sample by what the arm really did: the reward its record measured (tool path
and knocked bottles), falling back, and saying so, to the geometric eq. 5 of its points."""

from __future__ import annotations

import asyncio
import json
from pathlib import Path

import msgspec
import numpy as np
import pytest
from helpers.samples import measure, store_samples

from wamrt.bus import Bus, Subscription
from wamrt.config import ZenohConfig
from wamrt.learning import worker
from wamrt.learning.al import ALConfig, hgal
from wamrt.learning.hgl import hgl
from wamrt.learning.reward import evaluate
from wamrt.messages import LearnProgress, LearnRequest, TrajectoryRecord
from wamrt.sample import Sample
from wamrt.session import tool_config
from wamrt.task import SINGLE
from wamrt.trajectories.store import TrajectoryStore, sample_of

NODES = """
[[nodes]]
name = "learner-a"
kind = "learner"
"""
REQUEST = msgspec.to_builtins(LearnRequest(method="HGL"))


def detour(amplitude: float, cut: int = 30, connect: int = 90, n: int = 60) -> Sample:
    """The straight line with a smooth detour of *amplitude* (m, towards +x) between original[cut] and
    original[connect]: clear of both bottles (clearance 0.075 m) for any amplitude above 0.08 m."""
    original = SINGLE.arms[0].line()
    s = np.linspace(0.0, 1.0, n)
    ramp = np.clip(np.minimum(s, 1 - s) / 0.15, 0, 1)
    lateral = 3 * ramp**2 - 2 * ramp**3
    y = original[cut, 1] + (original[connect, 1] - original[cut, 1]) * s
    return Sample.from_correction(original, cut, np.column_stack([0.5 + amplitude * lateral, y]), connect)


def arms_of(samples: list[Sample]) -> list[dict]:
    """The samples as the learner node hands them to the worker: per-arm builtins, (x, y, z) points."""

    def xyz(p: np.ndarray) -> list[list[float]]:
        return np.column_stack([p, np.full(len(p), SINGLE.height)]).tolist()

    return [
        {"arm1": {"points": xyz(s.points), "original": xyz(s.original), "cut": s.cut, "connect": s.connect}}
        for s in samples
    ]


@pytest.fixture
def pair() -> tuple[list[Sample], np.ndarray]:
    """A wide detour (a) and a slightly narrower one (b), both clear of the bottles geometrically: b's shorter
    path makes it the better on its points, by a hair; their geometric rewards."""
    samples = [detour(0.12), detour(0.10)]
    geometric = np.array([float(evaluate(SINGLE, s.points).reward) for s in samples])
    assert bool(evaluate(SINGLE, np.stack([s.points for s in samples])).success.all())
    assert 0 < geometric[1] - geometric[0] < 0.01  # equal-ish: b ahead by its shorter path only
    return samples, geometric


def test_the_measured_knock_moves_the_weight_to_the_clean_sample(pair) -> None:
    samples, geometric = pair
    arms = arms_of(samples)
    geo = worker.learn(REQUEST, arms)
    assert geo["reward_source"] == ["geometric", "geometric"]
    np.testing.assert_allclose(geo["sample_rewards"], geometric)
    assert geo["weights"][1] > geo["weights"][0]  # on the points alone b wins
    # On the emulator the arm tracking b clipped bottle C1 (a knock its commanded points do not show); a ran
    # clean. The measured rewards as the intervention node stores them: -(α·D + B).
    lengths = [float(np.linalg.norm(np.diff(s.points, axis=0), axis=1).sum()) for s in samples]
    measured = [
        {"id": "sample-a", "reward": -SINGLE.alpha * lengths[0]},
        {"id": "sample-b", "reward": -(SINGLE.alpha * lengths[1] + 1)},
    ]
    out = worker.learn(REQUEST, arms, measured)
    assert out["reward_source"] == ["measured", "measured"]
    np.testing.assert_allclose(out["sample_rewards"], [m["reward"] for m in measured])
    np.testing.assert_allclose(out["geometric_rewards"], geometric)
    w = np.array(out["weights"])
    assert w[0] > w[1] and w.sum() == pytest.approx(1.0)  # the clean one is favoured now
    assert not np.allclose(w, geo["weights"])
    np.testing.assert_allclose(w, hgl(samples, SINGLE, 0.5, rewards=out["sample_rewards"]).weights, rtol=1e-12)
    # and the learned detour leans towards a's: wider than the geometric run's
    widest = {k: float(np.max(np.asarray(r["trajectories"]["arm1"])[:, 0])) for k, r in (("geo", geo), ("m", out))}
    assert widest["m"] > widest["geo"]


def test_a_sample_without_a_measured_reward_falls_back_to_its_geometric_one(pair) -> None:
    samples, geometric = pair
    measured = [{"id": "sample-a", "reward": float(geometric[0]) - 1.0}, {"id": "sample-b", "reward": None}]
    out = worker.learn(REQUEST, arms_of(samples), measured)
    assert out["reward_source"] == ["measured", "geometric"]
    np.testing.assert_allclose(out["sample_rewards"], [geometric[0] - 1.0, geometric[1]])
    assert out["weights"][1] > out["weights"][0]


@pytest.mark.parametrize(
    ("value", "why"),
    [(float("nan"), "not finite"), (float("-inf"), "not finite"), (0.5, "above 0"), ("-0.1", "not a number")],
)
def test_a_bad_measured_reward_is_an_error_naming_the_sample(pair, value, why) -> None:
    samples, _ = pair
    measured = [{"id": "sample-a", "reward": -0.1}, {"id": "sample-b", "reward": value}]
    with pytest.raises(ValueError, match=f"sample sample-b: measured reward .* {why}"):
        worker.learn(REQUEST, arms_of(samples), measured)


def test_hgal_starts_from_the_measured_weights(pair) -> None:
    samples, geometric = pair
    request = msgspec.to_builtins(LearnRequest(method="HGAL", rollouts=6, updates=3, seed=7))
    geo = worker.learn(request, arms_of(samples))
    # without measured rewards the worker's composition is al.hgal itself, draw for draw
    config = ALConfig(rollouts=6, updates=3)
    _, ref = hgal(SINGLE, samples, config, 7, hgl_epsilon=0.5)  # the seed: AL's own stream (SFC64)
    np.testing.assert_array_equal(np.asarray(geo["trajectories"]["arm1"]), ref.trajectories(SINGLE)["arm1"][0])
    measured = [{"id": "sample-a", "reward": float(geometric[0])}, {"id": "sample-b", "reward": geometric[1] - 1}]
    out = worker.learn(request, arms_of(samples), measured)
    assert out["reward_source"] == ["measured", "measured"]
    assert out["weights"][0] > out["weights"][1] and geo["weights"][1] > geo["weights"][0]
    assert not np.allclose(out["trajectories"]["arm1"], geo["trajectories"]["arm1"])


# --- through the learner node: a real daemon, a real store, asked over zenoh ------------------------------


async def recv_until(progress: Subscription[LearnProgress], request_id: str, state: str) -> LearnProgress:
    async with asyncio.timeout(10):
        while True:
            msg = (await progress.recv()).msg
            if msg is not None and msg.id == request_id and msg.state == state:
                return msg


async def test_the_learner_node_weights_by_the_measured_rewards_and_says_which(start_daemon, tmp_path: Path) -> None:
    ids = store_samples(tmp_path, 3)
    store = TrajectoryStore(tmp_path)
    samples = [sample_of(store.load(i)) for i in ids]
    geometric = np.array([float(evaluate(SINGLE, s.points).reward) for s in samples])
    best = int(np.argmax(geometric))
    clean = next(k for k in range(3) if k != best)
    unmeasured = 3 - best - clean
    # the geometrically best sample knocked a bottle on the arm; another ran clean; the third was not measured
    knocked = measure(tmp_path, ids[best], ["C1"])
    measure(tmp_path, ids[clean], [])
    used = np.array([store.load(i).reward if k != unmeasured else geometric[k] for k, i in enumerate(ids)])
    assert used[best] == pytest.approx(knocked.path_length * -SINGLE.alpha - 1)
    d = start_daemon(nodes=NODES, extra=f'[runtime]\nstate_dir = "{tmp_path}"\n')
    async with await Bus.open(tool_config(ZenohConfig(connect=[d.endpoint]))) as bus:
        progress = bus.subscribe("wamrt/test/learner/progress", LearnProgress, maxsize=16)
        request = LearnRequest(method="HGL", samples=ids, id="measured")
        replies = await bus.get("wamrt/test/learner/learn", TrajectoryRecord, timeout=60, payload=request)
        assert len(replies) == 1 and replies[0].msg is not None, replies
        rec = replies[0].msg
        done = await recv_until(progress, "measured", "done")
    assert d.stop() == 0
    log = d.stderr()

    by_id = {w.id: w for w in rec.sample_weights}
    assert [w.id for w in rec.sample_weights] == ids == rec.parents
    sources = {k: by_id[ids[k]].reward_source for k in range(3)}
    assert sources == {best: "measured", clean: "measured", unmeasured: "geometric"}
    np.testing.assert_allclose([w.reward for w in rec.sample_weights], used)
    np.testing.assert_allclose([w.geometric_reward for w in rec.sample_weights], geometric, atol=1e-9)
    weights = np.array([w.weight for w in rec.sample_weights])
    np.testing.assert_allclose(weights, hgl(samples, SINGLE, 0.5, rewards=used).weights, rtol=1e-9)
    # the knock costs the geometrically best sample its lead: the least weight now, less than on its points
    assert weights[best] == weights.min() and weights[best] < hgl(samples, SINGLE, 0.5).weights[best]
    assert "2 measured and 1 geometric" in rec.note, rec.note
    assert done.sample_weights == rec.sample_weights and done.result == rec.id
    assert TrajectoryStore(tmp_path).load(rec.id) == rec  # stored with its weights
    fallback = [line for line in log.splitlines() if "no measured reward" in line]
    assert len(fallback) == 1 and ids[unmeasured] in fallback[0] and ids[best] not in fallback[0], log


async def test_an_unreadable_measured_reward_is_an_error_naming_the_sample(start_daemon, tmp_path: Path) -> None:
    """JSON has no inf or NaN: a measured reward out of range in a hand-edited file fails the request naming
    the file; the node stays up and answers the next request, and a request for every sample skips the file,
    saying so."""
    ids = store_samples(tmp_path, 2)
    store = TrajectoryStore(tmp_path)
    good = msgspec.to_builtins(measure(tmp_path, ids[0], []))
    good["id"] = "sample-bad"
    text = json.dumps(good).replace(f'"reward": {good["reward"]!r}', '"reward": -1e999')
    assert "-1e999" in text
    (store.dir / "sample-bad.json").write_text(text)
    d = start_daemon(nodes=NODES, extra=f'[runtime]\nstate_dir = "{tmp_path}"\n')
    async with await Bus.open(tool_config(ZenohConfig(connect=[d.endpoint]))) as bus:
        progress = bus.subscribe("wamrt/test/learner/progress", LearnProgress, maxsize=16)
        bad = LearnRequest(method="HGL", samples=[ids[0], "sample-bad"], id="bad")
        replies = await bus.get("wamrt/test/learner/learn", TrajectoryRecord, timeout=60, payload=bad)
        assert len(replies) == 1 and replies[0].msg is None, replies
        assert "learn bad" in replies[0].error and "sample-bad.json" in replies[0].error, replies[0].error
        assert "$.reward" in replies[0].error, replies[0].error
        failed = await recv_until(progress, "bad", "failed")
        assert "sample-bad.json" in failed.detail
        every = LearnRequest(method="HGL", id="every")
        replies = await bus.get("wamrt/test/learner/learn", TrajectoryRecord, timeout=60, payload=every)
        assert len(replies) == 1 and replies[0].msg is not None, replies
        rec = replies[0].msg
        assert sorted(rec.parents) == sorted(ids) and "skipped 1 unreadable file(s): sample-bad.json" in rec.note
        assert {w.id: w.reward_source for w in rec.sample_weights} == {ids[0]: "measured", ids[1]: "geometric"}
        assert d.proc.poll() is None
