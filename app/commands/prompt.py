"""``langnav prompt``: the exact prompt at step T while following the teacher from the start."""

from __future__ import annotations

import argparse
import sys

from app.data import add_data_arguments, open_dataset
from app.output import emit
from core.errors import ConfigError
from core.prompting import PromptOptions
from core.prompting.teacher_prompts import teacher_prompt


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("prompt", help="print the prompt the agent sees at a step of the teacher path")
    add_data_arguments(parser)
    parser.add_argument("--instr-id", required=True, help="instruction id PATHID_K, e.g. 1_0 (R2R: 6488_0)")
    parser.add_argument("--step", type=int, default=1, help="1-based step (default 1)")
    parser.add_argument("--answer", action="store_true", help="also print the teacher's answer")
    parser.add_argument("--objects", action="store_true", help="include object details in view descriptions")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.step < 1:
        raise ConfigError("--step", args.step, "a step number from 1")
    dataset = open_dataset(args)
    prompt, answer = teacher_prompt(dataset, args.split, args.instr_id, args.step, PromptOptions(object_details=args.objects))
    if args.json:
        emit({"instr_id": args.instr_id, "step": args.step, "prompt": prompt, "answer": answer}, True, "")
    else:
        sys.stdout.write(prompt)
        if args.answer:
            sys.stdout.write(answer + "\n")
    return 0
