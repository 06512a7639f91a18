"""The R2R world: dataset files, navigation graphs, views and candidates, captions, simulator.

Importable without torch. Public names are re-exported here.
"""

from core.world.captions import CaptionOverlay, CaptionSource, CaptionStore, DetectedObject, ViewCaption
from core.world.dataset import Dataset
from core.world.episodes import Episode, parse_instr_id
from core.world.graph import NavGraph, load_connectivity
from core.world.simulator import Candidate, Simulator, SimState
from core.world.teacher import teacher_choice, teacher_viewpoint

__all__ = [
    "Candidate", "CaptionOverlay", "CaptionSource", "CaptionStore", "Dataset", "DetectedObject",
    "Episode", "NavGraph", "SimState", "Simulator", "ViewCaption", "load_connectivity", "parse_instr_id",
    "teacher_choice", "teacher_viewpoint",
]
