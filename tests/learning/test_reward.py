"""Eq. 5 from geometry: path length, segment-exact bottle test, dual-task halving, the fast kernel."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from wamrt.learning.batch import evaluate_params, initial_mean, task_model
from wamrt.learning.reward import (
    bottles_knocked,
    evaluate,
    path_length,
    polyline_distance,
    reward,
    terms_time_major,
)
from wamrt.task import ALPHA, DUAL, SINGLE


def detour(amplitude: float, n: int = 100) -> np.ndarray:
    """The single-arm line bent sideways by *amplitude* between y = 0.15 and y = −0.35 (smooth ramps)."""
    line = SINGLE.arms[0].line(n)
    y = line[:, 1]
    bump = np.clip((0.25 - np.abs(y + 0.1)) / 0.1, 0.0, 1.0)
    out = line.copy()
    out[:, 0] += amplitude * (3 * bump**2 - 2 * bump**3)
    return out


def test_straight_line_length_bottles_and_reward():
    line = SINGLE.arms[0].line()
    assert path_length(line) == pytest.approx(0.8)
    assert bottles_knocked(line, SINGLE.arms[0].bottle_xy, SINGLE.clearance) == 2
    assert reward(SINGLE, line) == pytest.approx(-0.1 * 0.8 - 2)
    terms = evaluate(SINGLE, detour(0.12))
    assert terms.knocked == 0 and terms.success
    assert terms.reward == pytest.approx(-0.1 * path_length(detour(0.12)))


def test_polyline_distance_is_the_segment_distance():
    rng = np.random.default_rng(3)
    paths = rng.uniform(-1, 1, (20, 6, 2))
    point = np.array([0.1, -0.2])
    dense = np.concatenate(
        [
            a + np.linspace(0, 1, 2001)[:, None] * (b - a)
            for a, b in zip(paths[:, :-1].reshape(-1, 2), paths[:, 1:].reshape(-1, 2), strict=True)
        ]
    ).reshape(20, 5 * 2001, 2)
    brute = np.linalg.norm(dense - point, axis=-1).min(axis=-1)
    np.testing.assert_allclose(polyline_distance(paths, point), brute, atol=2e-3)
    assert np.all(polyline_distance(paths, point) <= brute + 1e-12)


def test_a_segment_between_far_vertices_still_knocks():
    # two points 0.2 m either side of bottle C1: no vertex within the clearance, the segment crosses the bottle
    path = np.array([[0.5, 0.2], [0.5, -0.1]])
    assert np.linalg.norm(path - [0.5, 0.0], axis=1).min() > SINGLE.clearance
    assert bottles_knocked(path, np.array([[0.5, 0.0]]), SINGLE.clearance) == 1
    # passing at clearance + 1 mm misses, at clearance − 1 mm hits
    for off, hit in ((SINGLE.clearance + 1e-3, 0), (SINGLE.clearance - 1e-3, 1)):
        p = np.array([[0.5 + off, 0.3], [0.5 + off, -0.3]])
        assert bottles_knocked(p, np.array([[0.5, 0.0]]), SINGLE.clearance) == hit


def test_batches_of_trajectories():
    batch = np.stack([SINGLE.arms[0].line(), detour(0.05), detour(0.12), detour(-0.2)])
    terms = evaluate(SINGLE, batch)
    assert terms.reward.shape == (4,)
    np.testing.assert_array_equal(terms.knocked, [2, 2, 0, 0])
    np.testing.assert_array_equal(terms.success, [False, False, True, True])
    assert terms.reward[2] > terms.reward[3]  # the smaller detour is shorter


def test_dual_task_halves_length_and_bottles():
    a1, a2 = DUAL.arms
    straight = {"arm1": a1.line(), "arm2": a2.line()}
    assert reward(DUAL, straight) == pytest.approx(0.5 * (-0.1 * 1.6 - 4))
    mirrored = np.column_stack([1.0 - detour(0.12)[:, 0], -detour(0.12)[:, 1]])  # arm 2's frame
    terms = evaluate(DUAL, {"arm1": detour(0.12), "arm2": a2.line()})
    assert terms.knocked == 1.0 and not terms.success
    both = evaluate(DUAL, [detour(0.12), mirrored])
    assert both.success and both.length == pytest.approx(path_length(detour(0.12)))


def test_third_coordinate_counts_in_length_not_in_bottles():
    path = np.column_stack([detour(0.12), np.linspace(0.15, 0.45, 100)])
    assert path_length(path) == pytest.approx(np.hypot(path_length(detour(0.12)), 0.0), rel=0.2)
    assert path_length(path) > path_length(detour(0.12))
    assert evaluate(SINGLE, path).success


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_fast_kernel_matches_reference(dtype):
    rng = np.random.default_rng(7)
    amps = rng.uniform(0.06, 0.09, 400)  # around the clearance: many need the exact segment test
    paths = np.stack([detour(a, 60) for a in amps]) + rng.normal(0, 0.004, (400, 60, 2))
    paths[:50, ::2] += rng.normal(0, 0.03, (50, 30, 2))  # long segments
    bottles = SINGLE.arms[0].bottle_xy
    coords = np.ascontiguousarray(paths.transpose(2, 1, 0)).astype(dtype)
    length, hits = terms_time_major(coords, bottles, SINGLE.clearance)
    ref = bottles_knocked(paths.astype(dtype).astype(float), bottles, SINGLE.clearance)
    np.testing.assert_allclose(length, path_length(paths), rtol=1e-5 if dtype == np.float32 else 1e-12)
    assert 0 < ref.sum() < 2 * len(paths)  # both outcomes occur
    np.testing.assert_array_equal(hits, ref)


def test_alpha_is_a_task_parameter():
    assert SINGLE.alpha == DUAL.alpha == ALPHA == 0.1  # eq. 5's α per metre (docs/learning.md §5)
    steep = dataclasses.replace(SINGLE, alpha=0.25)
    line = SINGLE.arms[0].line()
    assert reward(steep, line) == pytest.approx(-0.25 * 0.8 - 2)
    theta = initial_mean(task_model(SINGLE))[:, None]  # the batched learners read it too
    r_steep, r_default = (
        evaluate_params(task_model(steep), theta)[0][0],
        evaluate_params(task_model(SINGLE), theta)[0][0],
    )
    length = (2 + r_default) / -0.1
    assert length == pytest.approx(0.8, abs=1e-3) and r_steep == pytest.approx(-0.25 * length - 2)
    # docs/learning.md §5: a 1 m path knocking one bottle; B's share of the penalty at α = 0.1, and the α of each
    # reading of "B about 80 %": share B/(B + αD) = 0.8 → α = 0.25 /m; αD = 0.2·B → α = 0.2 /m
    d, b = 1.0, 1.0
    assert b / (b + ALPHA * d) == pytest.approx(0.909, abs=1e-3)
    assert b / (b + 0.25 * d) == pytest.approx(0.8) and 0.2 * d == pytest.approx(0.2 * b)


def _adversarial_paths(dtype) -> np.ndarray:
    """Single-arm paths (M, N, 2) that sit on the bottle test's edges: vertices within a few ulps of the
    clearance either side, segments tangent to it, crossings between far vertices, zero-length segments."""
    c, r = SINGLE.arms[0].bottle_xy[0], SINGLE.clearance
    ulp = float(np.finfo(dtype).eps)
    out = []
    y = np.linspace(0.4, -0.4, 60)
    for k in range(-8, 9):  # a straight pass at distance r·(1 + k·ulp): tangent within rounding
        out.append(np.column_stack([np.full_like(y, c[0] + r * (1 + k * ulp)), y]))
    for k in range(-8, 9):  # a vertex exactly beside the bottle at distance r·(1 + k·ulp), the rest far away
        p = np.column_stack([np.full_like(y, c[0] + 0.3), y])
        p[30] = c + [r * (1 + k * ulp), 0.0]
        out.append(p)
    normal = np.array([1.0, 1.0]) / np.sqrt(2.0)
    for k in range(-8, 9):  # two far vertices whose segment passes at r·(1 + k·ulp) (diagonal, no vertex near)
        p = np.column_stack([np.full_like(y, c[0] + 0.3), y])
        offset = r * (1 + k * ulp) * normal  # the segment runs along (1, −1), at that distance from c
        p[29], p[30] = c + offset + [-0.2, 0.2], c + offset + [0.2, -0.2]
        out.append(p)
    for k in (-2, 0, 2):  # repeated points (zero-length segments) at the edge and inside
        p = np.column_stack([np.full_like(y, c[0] + r * (1 + k * ulp)), y])
        p[25:35] = p[30]
        out.append(p)
    p = np.column_stack([np.full_like(y, c[0]), y])  # straight through: vertex hits
    out.append(p)
    out.append(np.repeat(c[None] + [r, 0.0], 60, axis=0))  # a path that never moves, on the clearance
    return np.stack(out).astype(dtype)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_fast_kernel_matches_reference_on_adversarial_paths(dtype):
    paths = _adversarial_paths(dtype)
    bottles = SINGLE.arms[0].bottle_xy
    coords = np.ascontiguousarray(paths.transpose(2, 1, 0))
    length, hits = terms_time_major(coords, bottles, SINGLE.clearance)
    ref = bottles_knocked(paths.astype(float), bottles, SINGLE.clearance)
    np.testing.assert_array_equal(hits, ref)
    assert 0 < ref.sum() < len(paths)  # both outcomes among the near ties
    np.testing.assert_allclose(length, path_length(paths.astype(float)), rtol=1e-5 if dtype == np.float32 else 1e-12)
    # relative coordinates (as evaluate_params passes them): the same decision on the shifted vertices
    shift = bottles[0]
    rel = (paths.astype(float) - shift).astype(dtype)
    _, hits_rel = terms_time_major(np.ascontiguousarray(rel.transpose(2, 1, 0)), bottles - shift, SINGLE.clearance)
    np.testing.assert_array_equal(hits_rel, bottles_knocked(rel.astype(float), bottles - shift, SINGLE.clearance))
