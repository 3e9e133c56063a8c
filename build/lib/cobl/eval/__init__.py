"""Evaluation: per-episode metrics and their aggregation (paper §V-A)."""
