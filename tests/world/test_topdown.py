"""Top-down map data: floors split at height gaps, edges once, paths with repeats merged."""

from __future__ import annotations

from core.world.topdown import split_floors, topdown_map


def test_map_of_synthetic_scan_has_two_floors_and_every_edge_once(synthetic_world):
    graph = synthetic_world.dataset().graph(synthetic_world.SCAN)
    world_map = topdown_map(graph)
    assert set(world_map.nodes) == {"a", "b", "c", "d", "e", "f"}  # excluded x is not drawn
    assert len(world_map.floors) == 2
    assert world_map.floor_of("d") == 1 and {world_map.floor_of(v) for v in "abcef"} == {0}
    expected = {tuple(sorted(e)) for e in synthetic_world.EDGES}
    assert set(world_map.edges) == expected and len(world_map.edges) == len(expected)
    assert (world_map.nodes["c"].x, world_map.nodes["c"].y) == (2.5, 2.0)


def test_path_points_merge_consecutive_repeats(synthetic_world):
    world_map = topdown_map(synthetic_world.dataset().graph(synthetic_world.SCAN))
    points = world_map.path_points(["e", "a", "a", "c", "a"])
    assert [p.viewpoint for p in points] == ["e", "a", "c", "a"]


def test_split_floors_gap_threshold():
    assignment, floors = split_floors({"p": 0.0, "q": 0.4, "r": 0.9, "s": 3.0, "t": 3.2}, gap=1.0)
    assert assignment == {"p": 0, "q": 0, "r": 0, "s": 1, "t": 1}
    assert [(f.low, f.high) for f in floors] == [(0.0, 0.9), (3.0, 3.2)]
    assert split_floors({}, gap=1.0) == ({}, ())


def test_a_floor_just_below_zero_is_labelled_0_0_m_not_minus_0_0():
    from core.world.topdown import Floor

    assert Floor(0, -0.04, 0.2).label == "floor 0 (0.0 m)"  # real R2R scans have such floors (the map legend read -0.0 m)
    assert Floor(1, -3.26, -3.0).label == "floor 1 (-3.3 m)" and Floor(2, 2.95, 3.1).label == "floor 2 (3.0 m)"
