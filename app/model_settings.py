"""``--dtype``, ``--threads`` and ``--device``: the precision a command loads its LM in, the CPU
threads and the device it computes on, declared once for the commands that load one."""

from __future__ import annotations

import argparse

from core.policy.device import DEVICE_FORMS
from core.policy.precision import DTYPES


def add_dtype_argument(parser: argparse.ArgumentParser, default_help: str = "auto: as its weights were saved",
                       note: str = "") -> None:
    """``--dtype {auto,float32,bfloat16,float16}`` (default None: ``default_help`` says what;
    ``note``, when given, ends the help)."""
    parser.add_argument("--dtype", choices=DTYPES, default=None,
                        help=f"precision to load the LM's weights in (default {default_help}); bfloat16 halves the "
                             "memory of a float32 checkpoint (the public LangNav LLaMA-2-7B: 27 GB in float32), "
                             "at a few hundredths in log-probabilities" + (f"; {note}" if note else ""))


#: what ``--threads`` defaults to while an LM decides (`core.policy.lm.set_threads`)
DECIDING_THREADS = "1 for a model under 100M parameters, torch's default, one per core, for a larger one"


def add_threads_argument(parser: argparse.ArgumentParser,
                         default_help: str = f"while the LM decides (default: {DECIDING_THREADS})") -> None:
    """``--threads T`` (default None: `core.policy.lm.set_threads`' rule; ``default_help`` ends
    the help), checked by `checked_threads`."""
    parser.add_argument("--threads", type=int, default=None, metavar="T", help=f"CPU threads for torch {default_help}")


def checked_threads(threads: int | None) -> int | None:
    """``--threads`` when None or ≥ 1 (`core.policy.lm.check_threads`); else a `ConfigError`
    naming ``--threads``, for a command to raise before any work."""
    from app.errors import settings_as_flags
    from core.policy.lm import check_threads

    with settings_as_flags():
        return check_threads(threads)


def add_device_argument(parser: argparse.ArgumentParser, what: str = "decides") -> None:
    """``--device DEVICE`` (default None: the CPU), checked by `core.policy.device.check_device`
    before any work; ``what`` the LM does there (help text)."""
    parser.add_argument("--device", default=None, metavar="DEVICE",
                        help=f"where the LM {what}: {DEVICE_FORMS} (default cpu); the model loads on the CPU, "
                             "then moves there")
