"""The world on the hand-built `SyntheticWorld` (tests/conftest.py): graph, candidates, captions,
simulator. Every expected value below follows from the hand-set poses by the rules of
LANGNAV_FORMAT §2–§4."""

from __future__ import annotations

import math

import pytest

from core.errors import LangNavError, UnknownIdError
from core.world import CaptionOverlay, Simulator
from core.world.captions import OverrideError
from core.world.views import view_elevation, view_heading

SCAN = "synth01"


@pytest.fixture
def dataset(synthetic_world):
    return synthetic_world.dataset()


def test_scans_and_splits(dataset):
    assert dataset.scans() == [SCAN]
    assert dataset.splits() == ["train", "val_seen"]
    assert [e.path_id for e in dataset.episodes("val_seen")] == [1, 2]
    assert [(e.path_id, k) for e, k in dataset.instructions("val_seen")] == [(1, 0), (1, 1), (1, 2), (2, 0), (2, 1), (2, 2)]


def test_scans_are_the_scans_with_a_graph_in_the_order_scans_txt_gives(synthetic_world):
    """A scans.txt that lists a scan with no graph file (R2R's full 90-scan list beside some of the
    graphs) or leaves out one that has a graph does not decide which scans the dataset has: the
    graph files do, as they do for its episodes; scans.txt gives their order."""
    connectivity = synthetic_world.root / "connectivity"
    other = connectivity / "synth02_connectivity.json"
    other.write_text((connectivity / f"{SCAN}_connectivity.json").read_text(encoding="utf-8"), encoding="utf-8")
    (connectivity / "scans.txt").write_text("nosuchscan\nsynth01\n", encoding="utf-8")
    assert synthetic_world.dataset().scans() == [SCAN, "synth02"]
    (connectivity / "scans.txt").write_text("synth02\nsynth01\n", encoding="utf-8")
    assert synthetic_world.dataset().scans() == ["synth02", SCAN]


def test_graph_positions_edges_and_distances(dataset):
    graph = dataset.graph(SCAN)
    assert len(graph) == 6 and "x" not in graph  # the excluded viewpoint is not part of the graph
    assert graph.position("d") == (2.5, 4.5, 2.0)
    assert graph.camera_height("a") == 1.5
    assert sorted(graph.neighbours("a")) == ["b", "c", "e", "f"]
    assert graph.is_edge("a", "b") and graph.is_edge("b", "a") and not graph.is_edge("b", "f")
    assert graph.edge_length("c", "d") == pytest.approx(math.hypot(2.5, 2.0))
    # e -> d: e-a (3) + a-c (sqrt(2.5²+2²)) + c-d (sqrt(2.5²+2²)) beats going round by b
    assert graph.shortest_path("e", "d") == ["e", "a", "c", "d"]
    assert graph.distance("e", "d") == pytest.approx(3.0 + 2 * math.hypot(2.5, 2.0))
    assert graph.distance("b", "f") == pytest.approx(2.0 + math.hypot(0.3, 4.0))
    assert graph.distance("a", "a") == 0.0


def test_unknown_viewpoint_is_a_clear_error(dataset):
    graph = dataset.graph(SCAN)
    with pytest.raises(UnknownIdError, match="excluded viewpoint 'x'"):
        graph.position("x")
    with pytest.raises(UnknownIdError, match="'nowhere'"):
        graph.shortest_path("nowhere", "a")


def test_candidate_order_and_point_ids(dataset):
    graph = dataset.graph(SCAN)
    # b (heading 0) and f (heading 4.3°) share view 12; c at 51.3° -> bin 2; e behind -> bin 6
    assert [(b.viewpoint, b.view) for b in graph.bearings("a")] == [("b", 12), ("f", 12), ("c", 14), ("e", 18)]
    # from c: d is ahead and up (38.7° > 15°) -> row 2; a at 231.3° -> bin 8; b at 270° -> bin 9
    assert [(b.viewpoint, b.view) for b in graph.bearings("c")] == [("d", 24), ("a", 20), ("b", 21)]
    # from d, c is behind and below -> row 0
    assert [(b.viewpoint, b.view) for b in graph.bearings("d")] == [("c", 6)]
    bearing = graph.bearings("c")[0]
    assert bearing.elevation == pytest.approx(math.atan2(2.0, 2.5))
    assert bearing.distance == pytest.approx(math.hypot(2.5, 2.0))


def test_captions_and_overlay(dataset, synthetic_world):
    caption = dataset.captions.caption(SCAN, "a", 12)
    assert caption.global_cap == "a view 12"
    assert [o.obj_class for o in caption.dense_cap] == ["table", "cup", "table", "lamp"]
    assert caption.dense_cap[0].area == 100 * 50
    assert dataset.captions.caption(SCAN, "a", 14).global_cap == dataset.captions.caption(SCAN, "a", 18).global_cap
    overlay = CaptionOverlay(dataset.captions, {(SCAN, "a", 12): "an edited view"})
    assert overlay.caption(SCAN, "a", 12).global_cap == "an edited view"
    assert overlay.caption(SCAN, "a", 12).dense_cap == caption.dense_cap
    assert overlay.caption(SCAN, "a", 13).global_cap == "a view 13"
    stacked = overlay.with_overrides({(SCAN, "a", 13): "another edit"})
    assert stacked.caption(SCAN, "a", 12).global_cap == "an edited view"
    assert stacked.caption(SCAN, "a", 13).global_cap == "another edit"
    assert overlay.caption(SCAN, "a", 13).global_cap == "a view 13"  # the first overlay is unchanged
    assert synthetic_world.load(synthetic_world.captions_file)["a"]["12"]["global_cap"] == "a view 12"
    with pytest.raises(UnknownIdError, match="out of range"):
        dataset.captions.caption(SCAN, "a", 36)


BAD_OVERRIDES = [
    ({(SCAN, "a", 36): "a hall"}, "view is a number 0..35, got 36"),
    ({(SCAN, "a", "12"): "a hall"}, "view is a number 0..35, got '12'"),
    ({(SCAN, "a", True): "a hall"}, "view is a number 0..35, got True"),
    ({(SCAN, "a"): "a hall"}, "expected a (scan, viewpoint, view) key"),
    ({"a": "a hall"}, "expected a (scan, viewpoint, view) key"),
    ({(SCAN, "", 3): "a hall"}, "non-empty ids"),
    ({(SCAN, "a", 12): None}, "the replacement is text, got NoneType"),
    ({(SCAN, "a", 12): 7}, "the replacement is text, got int"),
    ({(SCAN, "a", 12): "  "}, "an empty caption"),
    ({(SCAN, "a", 12): "a hall\nway"}, "a caption is one line"),
    ({(SCAN, "a", 12): "a hall\x1bway"}, "holds the control character U+001B"),
]


@pytest.mark.parametrize(("overrides", "problem"), BAD_OVERRIDES, ids=[p for _, p in BAD_OVERRIDES])
def test_a_bad_override_is_refused_where_the_overlay_is_built(dataset, overrides, problem):
    """A key that is no view, or text that is no caption, was taken and then never used (a view
    36, a view given as "12"), dropped (None) or failed in the templater far away (7)."""
    with pytest.raises(OverrideError) as caught:
        CaptionOverlay(dataset.captions, overrides)
    assert str(caption_key := next(iter(overrides))) in str(caught.value) and problem in str(caught.value), caption_key
    with pytest.raises(OverrideError, match="caption override"):
        CaptionOverlay(dataset.captions).with_overrides(overrides)


def test_an_override_of_a_viewpoint_without_captions_is_refused_on_the_scans_first_read(dataset):
    overlay = CaptionOverlay(dataset.captions, {(SCAN, "a0", 4): "a hall", (SCAN, "a", 4): "a room"})
    with pytest.raises(OverrideError, match=r"caption override \('synth01', 'a0', 4\): names no view the captions hold "
                                            r"\(.*synth01.json: a0: viewpoint has no captions\)"):
        overlay.caption(SCAN, "a", 4)


def test_simulator_reset_step_stop(dataset):
    episode, index = dataset.episode("val_seen", "1_0")
    simulator = Simulator(dataset)
    state = simulator.reset(episode, index)
    assert (state.scan, state.viewpoint, state.view, state.path) == (SCAN, "e", 18, ["e"])  # heading π -> bin 6
    assert simulator.instruction == "Walk north and climb the stairs. "
    candidates = simulator.candidates()
    assert [(c.index, c.viewpoint, c.view, c.caption.global_cap) for c in candidates] == [(0, "a", 12, "e view 12")]
    state = simulator.step(candidates[0])
    assert (state.viewpoint, state.view) == ("a", 12)
    state = simulator.step(2)  # c, by index
    state = simulator.step(0)  # d, up the stairs
    assert (state.viewpoint, state.view, state.path) == ("d", 24, ["e", "a", "c", "d"])
    # after climbing, the way back down reads as the down row
    assert [c.view for c in simulator.candidates()] == [6]
    trajectory = state.trajectory()
    assert trajectory[0] == ["e", math.pi, 0.0]
    assert trajectory[-1] == ["d", view_heading(24), view_elevation(24)] == ["d", 0.0, pytest.approx(math.radians(30))]
    simulator.stop()
    with pytest.raises(LangNavError, match="stopped"):
        simulator.step(0)


def test_simulator_rejects_bad_moves(dataset):
    episode, _ = dataset.episode("val_seen", "2_0")
    simulator = Simulator(dataset)
    with pytest.raises(LangNavError, match="reset"):
        simulator.candidates()
    simulator.reset(episode, 0)
    with pytest.raises(UnknownIdError, match="not navigable"):
        simulator.step(5)
    foreign = Simulator(dataset)
    foreign.reset(*dataset.episode("val_seen", "1_0"))
    with pytest.raises(UnknownIdError, match="not navigable"):
        simulator.step(foreign.candidates()[0])  # index 0 exists here, but it is a different viewpoint
    with pytest.raises(UnknownIdError, match="no instruction 3"):
        simulator.reset(episode, 3)


def test_episode_lookup(dataset):
    episode, index = dataset.episode("val_seen", "2_1")
    assert (episode.path_id, index, episode.start, episode.goal) == (2, 1, "b", "c")
    assert episode.instr_ids() == ["2_0", "2_1", "2_2"]
    assert episode.distance == 2.5


def test_simulator_refuses_what_is_not_a_candidate_and_questions_before_reset(dataset):
    """`instruction` before `reset` says so as `candidates()` does; `step` takes a `Candidate` or
    an int index, and a bool, a string or None is a `ConfigError` naming the argument, not a move."""
    import numpy as np

    from core.errors import ConfigError

    simulator = Simulator(dataset)
    with pytest.raises(LangNavError, match=r"no episode: call reset\(\) first"):
        simulator.instruction  # noqa: B018
    simulator.reset(*dataset.episode("val_seen", "1_0"))
    for bad in (True, False, "0", None, 0.0):
        with pytest.raises(ConfigError, match=r"candidate=.*: a Candidate from candidates\(\) or its index .*stop\(\)"):
            simulator.step(bad)
    assert simulator.state.path == ["e"]
    assert simulator.step(np.int64(0)).viewpoint == "a"
