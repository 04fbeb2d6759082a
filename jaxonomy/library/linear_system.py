"""linear_system blocks (being written)."""

__all__: list[str] = []
