"""state_estimators blocks (being written)."""

__all__: list[str] = []
