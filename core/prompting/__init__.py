"""The LangNav templater: direction phrases, exact prompts, answer parsing. Torch-free."""

from core.prompting.answers import ParsedAnswer, normalise_answer, parse_answer, parse_panorama_answer
from core.prompting.directions import direction_phrase, view_offset
from core.prompting.template import (
    HEAD, STOP_ANSWER, Panorama, PanoramaCandidate, PromptHistory, PromptOptions, answer_text,
    build_panorama, describe_view,
)
from core.prompting.teacher_prompts import teacher_prompt

__all__ = [
    "HEAD", "STOP_ANSWER", "Panorama", "PanoramaCandidate", "ParsedAnswer", "PromptHistory",
    "PromptOptions", "answer_text", "build_panorama", "describe_view", "direction_phrase",
    "normalise_answer", "parse_answer", "parse_panorama_answer", "teacher_prompt", "view_offset",
]
