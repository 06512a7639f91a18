"""``--dtype``: the precision a command loads its LM in, declared once for every command that loads one."""

from __future__ import annotations

import argparse

from core.policy.precision import DTYPES


def add_dtype_argument(parser: argparse.ArgumentParser, default_help: str = "auto: as its weights were saved",
                       note: str = "") -> None:
    """``--dtype {auto,float32,bfloat16,float16}`` (default None: ``default_help`` says what;
    ``note``, when given, ends the help)."""
    parser.add_argument("--dtype", choices=DTYPES, default=None,
                        help=f"precision to load the LM's weights in (default {default_help}); bfloat16 halves the "
                             "memory of a float32 checkpoint (the public LangNav LLaMA-2-7B: 27 GB in float32), "
                             "at a few hundredths in log-probabilities" + (f"; {note}" if note else ""))
