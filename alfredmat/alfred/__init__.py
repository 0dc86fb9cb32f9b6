"""The ALFRED domain: vocabularies, trajectory files, geometry, masks and scenes (pure Python + numpy)."""
