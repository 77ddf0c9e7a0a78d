"""The synthetic user drives the FSM with a robot that follows the directional points at once (no arm, no
clock): the whole of Algorithm 1 for the single- and the dual-arm task, deterministic."""

from __future__ import annotations

import numpy as np
import pytest

from wamrt.backends.user.synthetic import SyntheticUser
from wamrt.intervention.fsm import InterventionFSM
from wamrt.learning.reward import evaluate
from wamrt.task import task


@pytest.mark.parametrize(("name", "seed"), [("single", 1), ("single", 2), ("dual", 1), ("dual", 3)])
def test_the_synthetic_user_corrects_the_run(name: str, seed: int) -> None:
    t_ = task(name)
    fsm = InterventionFSM(t_, {a.arm: a.line() for a in t_.arms})
    user = SyntheticUser(t_, "practised", seed)
    fsm.start(0.0)
    tools = {a.arm: np.append(a.line()[0], t_.height) for a in t_.arms}
    phases = []
    for k in range(30 * 90):  # 30 Hz frames, 10 Hz points, at most 90 s
        t = k / 30
        for arm, xyz in tools.items():
            user.observe_tool(arm, xyz[:2], t)
            fsm.on_tool(arm, xyz)
        fsm.on_frame(user.step(t), t)
        for e in user.pop_events():
            if e.gesture == "right_hand_raised":
                fsm.on_raise(t)
        if k % 3 == 0:
            tools.update(fsm.tick(t))
            if not phases or phases[-1] != fsm.phase:
                phases.append(fsm.phase)
        if fsm.phase == "done":
            break
    assert phases == ["execute", "posture", "follow", "connect", "execute", "done"], phases
    s = fsm.sample()
    assert s is not None and 0 < s.cut < s.connect < 100
    arms = [a.arm for a in t_.arms]
    for arm in arms:
        a = s.arm(arm)
        assert (a.cut, a.connect) == (fsm.cut, fsm.connect)  # one connect index for both arms
        np.testing.assert_allclose(a.points[: a.cut, :2], a.original[: a.cut, :2])
        np.testing.assert_allclose(a.points[len(a.points) - (100 - a.connect) :], a.original[a.connect :])
    terms = evaluate(t_, {arm: s.arm(arm).points[:, :2] for arm in arms})
    assert bool(terms.success), terms  # a practised user's correction clears every bottle (B = 0)
    assert fsm.ignored_gestures == 0
