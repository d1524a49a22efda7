"""The study stages, registered in run order: each module is one stage."""

from tools.stages import controller, preview, render, rollouts  # noqa: F401

# registration order is run order: preview, render, controller, rollouts (imports above are
# alphabetical, so the registry is sorted by `ORDER` in tools.study)
