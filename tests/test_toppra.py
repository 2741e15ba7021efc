"""Reach-avoid sets, reachable sets and time-optimal durations against toppra (an independent LP solver)."""

from __future__ import annotations

import numpy as np
import pytest

import pathgraph as pg
from conftest import random_spline, toppra_instance

CASES = [(name, seed, n) for name in ("panda", "ur5", "planar_2link") for seed in (11, 12, 13) for n in (100, 1000)]


def _sqrt(x: np.ndarray, scale: float) -> np.ndarray:
    """ṡ from ṡ² as toppra reports it: its LP leaves round-off of ~1e-16 where the bound is 0 (ṡ² < 1e-12
    times the largest ṡ², ``scale``², counts as 0, else its square root, 1e-8, would dominate the test)."""
    x = np.asarray(x, dtype=float)
    return np.sqrt(np.where(x < 1e-12 * scale**2, 0.0, x))


def _close(ours_x: np.ndarray, ref_x: np.ndarray, scale: float) -> float:
    """Largest relative difference in ṡ of two ṡ² bounds, floored at 1e-3 ``scale`` near ṡ = 0."""
    ours, ref = _sqrt(ours_x, scale), _sqrt(ref_x, scale)
    if ours.shape != ref.shape:
        raise AssertionError(f"shapes differ: {ours.shape} vs {ref.shape}")
    return float(np.max(np.abs(ours - ref) / np.maximum(ref, 1e-3 * scale)))


@pytest.mark.parametrize("name,seed,n", CASES)
def test_controllable_sets_and_durations_match_toppra(robots, name, seed, n):
    robot = robots[name]
    path = random_spline(robot, seed)
    grid = np.linspace(0.0, 1.0, n + 1)
    inst = toppra_instance(robot, path, grid)
    K = inst.compute_controllable_sets(0.0, 0.0)
    assert not np.isnan(K).any()
    ras = pg.reach_avoid_set(robot, path, n_grid=n, constraints=("torque", "velocity"))
    assert not ras.empty and ras.mask.all()
    scale = float(np.sqrt(K[:, 1]).max())
    assert _close(ras.x_upper, K[:, 1], scale) < 1e-6
    assert _close(ras.x_lower, K[:, 0], scale) < 1e-6
    traj = inst.compute_trajectory(0.0, 0.0)
    ours = ras.time_optimal(0.0).duration
    assert abs(ours - traj.duration) / traj.duration < 1e-4


@pytest.mark.parametrize("name", ["panda", "planar_2link"])
def test_moving_target_and_start_match_toppra(robots, name):
    """A target interval of non-zero speeds and a moving start: sets and durations still agree."""
    robot = robots[name]
    path = random_spline(robot, 21)
    grid = np.linspace(0.0, 1.0, 301)
    inst = toppra_instance(robot, path, grid)
    plane = pg.phase_plane(robot, path, n_grid=300, constraints=("torque", "velocity"))
    cap = float(np.sqrt(plane.x_adm_hi[-1]))  # fastest admissible speed at s = 1
    lo, hi, end = 0.2 * cap, 0.6 * cap, 0.4 * cap
    K = inst.compute_controllable_sets(lo, hi)
    ras = plane.reach_avoid_set(target=(lo, hi))
    scale = float(np.sqrt(K[:, 1]).max())
    assert _close(ras.x_upper, K[:, 1], scale) < 1e-6
    assert _close(ras.x_lower, K[:, 0], scale) < 1e-6
    sd0 = 0.5 * (ras.lower[0] + ras.upper[0])
    traj = inst.compute_trajectory(sd0, end)
    ras_end = plane.reach_avoid_set(target=(end, end))
    assert abs(ras_end.time_optimal(sd0).duration - traj.duration) / traj.duration < 1e-4


def interpolation_difference(robot, path) -> float:
    """Largest relative difference of the interpolation scheme's sets and toppra's, N = 200."""
    grid = np.linspace(0.0, 1.0, 201)
    K = toppra_instance(robot, path, grid, discretization="interpolation").compute_controllable_sets(0.0, 0.0)
    ras = pg.reach_avoid_set(
        robot, path, n_grid=200, constraints=("torque", "velocity"), discretization="interpolation"
    )
    scale = float(np.sqrt(K[:, 1]).max())
    return max(_close(ras.x_upper, K[:, 1], scale), _close(ras.x_lower, K[:, 0], scale))


@pytest.mark.parametrize("name", ["panda", "ur5"])
def test_interpolation_scheme_matches_toppra(robots, name):
    robot = robots[name]
    assert interpolation_difference(robot, random_spline(robot, 31)) < 1e-6


@pytest.mark.parametrize("name", ["panda", "planar_2link"])
def test_forward_reachable_sets_match_toppra(robots, name):
    robot = robots[name]
    path = random_spline(robot, 41)
    grid = np.linspace(0.0, 1.0, 201)
    L = toppra_instance(robot, path, grid).compute_reachable_sets(0.0, 0.1)
    rs = pg.forward_reachable_set(robot, path, start=(0.0, 0.1), n_grid=200, constraints=("torque", "velocity"))
    assert not np.isnan(L).any() and rs.mask.all()
    # toppra keeps L_0 = [0, 0.1²] as given; pathgraph also intersects it with the admissible region X_0
    assert rs.x_upper[0] == pytest.approx(min(0.01, rs.plane.x_adm_hi[0]), rel=1e-12)
    scale = float(np.sqrt(L[:, 1]).max())
    assert _close(rs.x_upper[1:], L[1:, 1], scale) < 1e-6
    assert _close(rs.x_lower[1:], L[1:, 0], scale) < 1e-6


def test_batch_equals_single(panda):
    paths = [random_spline(panda, seed) for seed in range(6)]
    batch = pg.reach_avoid_sets(panda, paths, n_grid=150)
    for path, ras in zip(paths, batch):
        single = pg.reach_avoid_set(panda, path, n_grid=150)
        np.testing.assert_array_equal(single.x_lower, ras.x_lower)
        np.testing.assert_array_equal(single.x_upper, ras.x_upper)
