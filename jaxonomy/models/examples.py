"""Example systems (being written)."""

__all__: list[str] = []
