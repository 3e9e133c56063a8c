"""cobl: CoBL-Diffusion for safe robot navigation among moving people (Mizuta & Leung, IROS 2024)."""

__version__ = "0.1.0"
