"""The embedded default world: procedural multi-floor houses in the R2R layout.

Houses (`layout`, `houses`, `objects`), what each view sees (`sight`), BLIP-style captions and
their error model (`captions`, `corruption`), R2R-style instructions (`instructions`), episodes,
the ground-truth ledger (`ledger`), the world builder (`world`) and the view renderer (`render`).
Importable without torch.
"""

from core.procgen.world import (
    DEFAULT_FINGERPRINT, GENERATOR_VERSION, WorldConfig, build_world, dataset_fingerprint, ensure_default_world, read_manifest,
)

__all__ = ["DEFAULT_FINGERPRINT", "GENERATOR_VERSION", "WorldConfig", "build_world", "dataset_fingerprint",
           "ensure_default_world", "read_manifest"]
