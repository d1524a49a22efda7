"""Failure detection and mitigation (arrives with the detector issue)."""

__all__: list[str] = []
