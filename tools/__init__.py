"""The `workbench` CLI, batch studies, previews, rerun logging and benchmarks."""

__all__: list[str] = []
