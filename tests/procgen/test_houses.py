"""Procedural houses: R2R-like graphs that never cross walls, typed rooms, stairs between floors,
objects placed inside their rooms by type."""

from __future__ import annotations

import math
from collections import Counter

import networkx as nx
import numpy as np
import pytest

from core.procgen.episodes import house_graph
from core.procgen.houses import make_house, scan_id, viewpoint_id
from core.procgen.objects import PRIORS, footprint
from core.procgen.sight import segment_blocked, wall_array

HOUSES = [make_house(7, i) for i in range(16)]


def test_ids_are_stable_and_shaped_like_matterport():
    assert scan_id(7, 0) == HOUSES[0].scan and len(scan_id(7, 0)) == 11 and scan_id(7, 1) != scan_id(7, 0)
    vp = viewpoint_id("abc", 3)
    assert len(vp) == 32 and int(vp, 16) >= 0 and vp == viewpoint_id("abc", 3)
    again = make_house(7, 3)
    assert again == HOUSES[3]


def test_floor_counts_room_types_and_sizes():
    floors = Counter(h.plan.floors for h in HOUSES)
    assert set(floors) == {1, 2, 3}
    kinds = Counter(r.kind for h in HOUSES for r in h.plan.rooms)
    for kind in ("kitchen", "living room", "dining room", "bedroom", "bathroom", "hallway", "office", "stairs", "closet"):
        assert kinds[kind] > 0, kind
    assert kinds["laundry room"] + kinds["garage"] + kinds["porch"] > 0
    for house in HOUSES:
        assert all(r.kind != "stairs" for r in house.plan.rooms) == (house.plan.floors == 1)
        assert len(house.plan.flights) == house.plan.floors - 1


def test_graphs_are_connected_and_r2r_like():
    degrees, lengths = [], []
    for house in HOUSES:
        graph = house_graph(house)
        assert nx.is_connected(graph)
        degrees += [d for _, d in graph.degree()]
        lengths += [w for _, _, w in graph.edges(data="weight")]
        points = np.array([v.position for v in house.viewpoints])
        gaps = np.linalg.norm(points[:, None] - points[None], axis=2) + np.eye(len(points)) * 99
        assert gaps.min() > 0.4
    assert 3.5 < sum(degrees) / len(degrees) < 4.6
    assert 1.8 < sum(lengths) / len(lengths) < 2.6 and max(lengths) < 4.5 and min(lengths) > 0.4


def test_edges_never_cross_walls():
    for house in HOUSES:
        walls = {f: wall_array(house, f) for f in range(house.plan.floors)}
        for a, b in house.edges:
            va, vb = house.viewpoints[a], house.viewpoints[b]
            if va.floor != vb.floor:
                continue  # the top of a flight: rises through the stairwell
            assert not segment_blocked((va.x, va.y), np.array([[vb.x, vb.y]]), walls[va.floor])[0], (house.scan, a, b)


def test_stairs_give_up_and_down_moves():
    steep = 0
    for house in HOUSES:
        for a, b in house.edges:
            pa, pb = house.viewpoints[a].position, house.viewpoints[b].position
            elevation = math.degrees(math.atan2(pb[2] - pa[2], math.hypot(pb[0] - pa[0], pb[1] - pa[1])))
            if abs(elevation) > 15:
                steep += 1
                assert house.viewpoints[a].role == "stairs" or house.viewpoints[b].role == "stairs"
    assert steep >= 3 * sum(h.plan.floors - 1 for h in HOUSES)


def test_objects_stand_in_their_rooms_by_type():
    for house in HOUSES:
        rooms = {r.id: r for r in house.plan.rooms}
        for obj in house.objects:
            room = rooms[obj.room]
            assert obj.kind in {k for k, _, _ in PRIORS[room.kind]}, (obj.kind, room.kind)
            box = footprint(obj)
            assert room.rect.x0 - 1e-6 <= box.x0 and box.x1 <= room.rect.x1 + 1e-6, obj
            assert room.rect.y0 - 1e-6 <= box.y0 and box.y1 <= room.rect.y1 + 1e-6, obj
            if obj.info.mount == "floor" and obj.kind != "rug":
                for vp in house.viewpoints:
                    if vp.floor == obj.floor and vp.role != "stairs":
                        inside = box.x0 < vp.x < box.x1 and box.y0 < vp.y < box.y1
                        assert not inside, (obj, vp)
    bedrooms = [r for h in HOUSES for r in h.plan.rooms if r.kind == "bedroom"]
    with_bed = sum(any(o.room == r.id and o.kind == "bed" for h in HOUSES for o in h.objects) for r in bedrooms)
    assert with_bed / len(bedrooms) > 0.8


@pytest.mark.parametrize("index", [0, 5])
def test_every_room_has_a_doorway(index):
    house = HOUSES[index]
    for room in house.plan.rooms:
        assert any(room.id in (d.a, d.b) for d in house.plan.doors), room
