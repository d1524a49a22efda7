"""The `workbench` command: thin typer wrappers that parse arguments and call plain functions.

User mistakes (unknown names, bad values, bad files) end in one line on stderr and exit code 2;
a traceback means a bug. One module per group of commands (``tools.cli.app.commands`` loads
them); importing this package loads nothing, so even an unusable ``MUJOCO_GL``, which fails
``import airsim``, is reported in one line.
"""

from __future__ import annotations

import sys

__all__ = ["main"]


def main() -> None:
    """The console entry point: load the commands, then run them (``tools.cli.app.main``)."""
    try:
        from tools.cli.app import commands
        from tools.cli.app import main as run
    except Exception as err:  # the GL backend is chosen on the first `import airsim`
        if type(err).__name__ != "GLBackendError":
            raise
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)
    commands()
    run()
