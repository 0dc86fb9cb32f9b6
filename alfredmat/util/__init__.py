"""Small shared helpers (atomic files, run records)."""
