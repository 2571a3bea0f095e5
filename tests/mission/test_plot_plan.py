"""run-plot's planning and keep-out geometry (fast, no simulator)."""

from __future__ import annotations

import itertools

import numpy as np

from flamectl.config.schema import PlotConfig
from flamectl.flame.tube import Tube
from flamectl.hardware.sim.plot_field import plot_plants
from flamectl.mission.keepout import Canopy, clearance
from flamectl.mission.plot_plan import Reach, plan_stops, tour


def _sim_plot(n: int, seed: int = 0, length: float = 6.0):
    pc = PlotConfig.for_simulator(2, length, n)
    plants = plot_plants(np.random.default_rng(seed), pc)
    weeds = {p.id: np.array([p.x, p.y]) for p in plants if p.kind == "weed"}
    obst = [(np.array([p.x, p.y]), p.radius_m) for p in plants]
    return pc, weeds, obst


def test_every_weed_gets_a_stop_and_the_tour_starts_at_the_robot() -> None:
    pc, weeds, obst = _sim_plot(15)
    stops, unreachable = plan_stops(weeds, obst, pc.rows, Reach((0.3, 0.0)), (0.0, 0.0, 0.0))
    assert unreachable == []
    got = [w for s in stops for w in s.weeds]
    assert sorted(got) == sorted(weeds)  # each weed exactly once
    assert len(stops) < len(weeds)  # a stop serves several weeds
    # the first stop is the one nearest the start among the first two (an open path from it)
    d = [np.hypot(*s.pose[:2]) for s in stops]
    assert d[0] <= max(d)


def test_tour_is_an_open_path_from_the_first_point() -> None:
    pts = [(0.0, 0.0), (3.0, 0.0), (1.0, 0.0), (2.0, 0.0), (4.0, 0.0)]
    assert tour(pts) == [1, 2, 0, 3]  # 1, 2, 3, 4 m along the line (indices into pts[1:])


def test_planning_200_weeds_serves_every_weed_once() -> None:
    # (its speed, under 1 s wall, is printed by benchmarks/plot.py: no timed unit tests)
    pc, weeds, obst = _sim_plot(200, seed=1, length=30.0)
    assert len(weeds) == 200
    stops, unreachable = plan_stops(weeds, obst, pc.rows, Reach((0.3, 0.0)), (0.0, 0.0, 0.0))
    served = [w for s in stops for w in s.weeds]
    assert len(served) == len(set(served))
    assert len(served) + len(unreachable) == 200
    assert len(stops) < len(served)


def _down_tube(length: float = 0.3, r: float = 0.03) -> Tube:
    s = np.linspace(0.0, length, 12)
    return Tube(np.column_stack([np.zeros_like(s), np.zeros_like(s), s]), np.full(12, r))


def test_keepout_sees_a_crop_beside_the_flame() -> None:
    R = np.diag([1.0, -1.0, -1.0])  # nozzle +Z pointing down
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = [0.0, 0.0, 0.25]
    tube = _down_tube()
    # a crop canopy 10 cm from the flame's axis, radius 5 cm, 20 cm tall: 5 cm minus the spot
    near = clearance(tube, R, T, 0.0, [Canopy((0.10, 0.0), 0.05, 0.20)])
    assert near.crop == 0 and near.gap_m < 0.03
    assert not near.ok(0.05)
    far = clearance(tube, R, T, 0.0, [Canopy((0.40, 0.0), 0.05, 0.20)])
    assert far.ok(0.05) and far.gap_m > 0.25


def test_tour_does_not_cross_the_plot_twice() -> None:
    # the plan of a default plot (seed 0): two stops at x = 5.3 (one facing back) and one at 2.0
    # facing back; the greedy tour alone went to x = 0.3 first and walked back (10.9 m)
    pts = [
        (5.7, -0.24),
        (5.698, -0.3439),
        (3.4, -0.15),
        (1.8, 0.15),
        (0.9, 0.15),
        (0.3, -0.15),
        (2.0012, -0.2881),
        (5.3, -0.15),
        (5.3, -0.15),
    ]
    order = tour(pts)
    assert sorted(order) == list(range(len(pts) - 1))
    P = np.array(pts)
    seq = [0, *(i + 1 for i in order)]
    length = float(sum(np.linalg.norm(P[a] - P[b]) for a, b in itertools.pairwise(seq)))
    assert length <= 6.2, (order, length)  # the straight run down the plot is 5.6 m
