"""Candidates on the real R2R graphs (LANGNAV_FORMAT §3): order and pointIds on every included
viewpoint of the val_seen scans, start views, and the view after a move up the stairs."""

from __future__ import annotations

import math

import pytest

from core.prompting import direction_phrase
from core.world.views import VISIBLE_HALF_ANGLE, elevation_row, start_view, view_heading, wrap_angle

pytestmark = pytest.mark.real_data
EPS = 1e-9


@pytest.fixture(scope="module")
def val_seen_graphs(r2r_dataset):
    scans = sorted({e.scan for e in r2r_dataset.episodes("val_seen")})
    return [r2r_dataset.graph(scan) for scan in scans]


def test_candidates_on_every_viewpoint(val_seen_graphs):
    viewpoints = moves = 0
    for graph in val_seen_graphs:
        for viewpoint in graph.viewpoints():
            bearings = graph.bearings(viewpoint)
            assert sorted(b.viewpoint for b in bearings) == sorted(graph.neighbours(viewpoint))
            x, y, z = graph.position(viewpoint)
            for b in bearings:
                ox, oy, oz = graph.position(b.viewpoint)
                assert b.heading == pytest.approx(math.atan2(ox - x, oy - y) % (2 * math.pi))
                assert b.distance == pytest.approx(graph.edge_length(viewpoint, b.viewpoint))
                # the candidate's own view looks at it: within half a bin, so well inside ±40°
                off = abs(wrap_angle(view_heading(b.view) - b.heading))
                assert off <= math.radians(15) + EPS and off <= VISIBLE_HALF_ANGLE
                assert b.view // 12 == elevation_row(b.elevation)
            moves += len(bearings)
            viewpoints += 1
    assert viewpoints > 5000 and moves > 3 * viewpoints


def test_start_views(r2r_dataset):
    for episode in r2r_dataset.episodes("val_seen"):
        view = start_view(episode.heading)
        assert 12 <= view < 24
        assert view % 12 == round(math.degrees(episode.heading) / 30) % 12


def test_after_climbing_stairs_level_neighbours_read_as_down(r2r_dataset):
    """Follow every val_seen reference path; after a move through an upper-row view, the current
    view stays in that row, so a level neighbour's phrase says "30 degree down"."""
    climbs = 0
    for episode in r2r_dataset.episodes("val_seen"):
        graph = r2r_dataset.graph(episode.scan)
        for here, there in zip(episode.path, episode.path[1:]):
            move = next(b for b in graph.bearings(here) if b.viewpoint == there)
            if move.view < 24:
                continue
            level = [b for b in graph.bearings(there) if b.view // 12 == 1]
            for b in level:
                assert direction_phrase(move.view, b.view).endswith(" and 30 degree down is, ")
            climbs += bool(level)
    assert climbs > 20


def test_caption_files_read_as_every_views_checks_read_them(r2r_dataset):
    """A good view is read by `_well_formed` without `_view`'s messages being built; the captions
    must be exactly what `_view`'s checks give, view by view, on real caption files (five scans:
    about 25,000 views and their detected objects)."""
    from core.textfiles import read_json
    from core.world.captions import _view, parse_caption_file  # noqa: PLC2701

    for scan in sorted({e.scan for e in r2r_dataset.episodes("val_seen")})[:5]:
        path = r2r_dataset.root / "captions" / f"{scan}.json"
        data = read_json(path)
        checked = {vp: tuple(_view(path, f"{vp}.{v}", views[str(v)]) for v in range(36)) for vp, views in data.items()}
        assert parse_caption_file(path, data) == checked
        assert any(view.dense_cap for views in checked.values() for view in views)
