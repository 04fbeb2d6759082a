"""math_ops blocks (being written)."""

__all__: list[str] = []
