"""Training the LangNav LM: ρ demonstrations, a tokenizer, presets, the trainer and the recipe.

Torch is imported inside functions only; `core.training.demonstrations` is torch-free.
"""

from core.training.demonstrations import DemoRecord, demonstrations, read_demos, write_demos

__all__ = ["DemoRecord", "demonstrations", "read_demos", "write_demos"]
