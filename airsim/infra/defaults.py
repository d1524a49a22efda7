"""The defaults every layer shares, written once: the capture size, the worker processes, the runway, the conditions.

A CLI option, a stage config, a workflow config and a library function that take one of these
read it from here (the test over every command and config checks that their values agree).
"""

from __future__ import annotations

RESOLUTION: tuple[int, int] = (360, 200)  # (width, height) [px] of a capture: the paper's
RESOLUTION_TEXT = "{}x{}".format(*RESOLUTION)  # the same as a command line writes it (``--resolution``)
WORKERS = 2  # processes of the parallel work (renders, samples, rollouts): the 2-core machine's count
RUNWAY = "KMWH"  # the paper's runway (Muscatine), where a single runway is analysed
CONDITIONS: tuple[str, ...] = ("morning-clear", "night-clear")  # the paper's analysed (and mined) conditions
CONDITIONS_TEXT = ",".join(CONDITIONS)  # as a command line writes them (``--conditions``)
