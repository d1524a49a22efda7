"""Neural reachable tubes (arrives with the tubes issue)."""

__all__: list[str] = []
