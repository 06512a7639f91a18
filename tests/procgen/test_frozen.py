"""The default world is frozen: the shipped model was trained on exactly these bytes.

If this fails, a change altered the default world's connectivity, annotations or captions. Either
revert it, or (deliberately) bump `GENERATOR_VERSION`, update `DEFAULT_FINGERPRINT` to the printed
value and retrain the shipped default model on the new world.
"""

from __future__ import annotations

import pytest

from core.procgen.world import DEFAULT_FINGERPRINT, WorldConfig, build_world, dataset_fingerprint, read_manifest


@pytest.mark.slow
def test_default_world_bytes_are_frozen(tmp_path):
    root = build_world(tmp_path / "default", WorldConfig())
    found = dataset_fingerprint(root)
    assert found == DEFAULT_FINGERPRINT, f"default world changed: fingerprint {found}"
    manifest = read_manifest(root)
    assert manifest["fingerprint"] == found
    assert manifest["splits"] == {"train": 1200, "val_seen": 120, "val_unseen": 120}
