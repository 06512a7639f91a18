"""The LangNav engine: world, prompting, evaluation (torch-free) and policy/training (torch).

Importing `core`, `core.world`, `core.prompting` or `core.eval` never imports torch.
"""
