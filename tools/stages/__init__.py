"""The study stages, registered in run order: each module is one stage."""

from tools.stages import preview, render  # noqa: F401  (registration order = run order)
