"""data_source blocks (being written)."""

__all__: list[str] = []
