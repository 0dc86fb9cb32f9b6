"""Preprocessing: ALFRED expert demonstrations → Parquet shards (design.md contract)."""
