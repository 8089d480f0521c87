"""Embedded scenario files (``paper.toml`` is the default scenario)."""
