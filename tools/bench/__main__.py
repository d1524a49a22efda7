"""Run the benchmarks: ``python -m tools.bench [sensor ...] [--quick]``.

A stage's benchmarks are listed on its record (``Stage.benches``, in run order); the ones that
measure no single stage are ``ACROSS_STAGES``. A benchmark that only runs its stage at a larger
size is a study file (``Bench.study``), run by ``tools.bench.study_bench``.
"""

from __future__ import annotations

import argparse
import importlib

ACROSS_STAGES = (
    "paper_scale",  # every stage of the paper study from unit costs timed here
    "gpu",  # the unit costs on CUDA and EGL beside this machine's CPU
    "ray_scaling",  # the executors: work units on a Ray cluster against the local pool
)
RENAMED = {
    "fd": "detector",  # 2026-12-18
    "fd_search": "detector_search",
    "reach": "tube",  # 2026-12-24: the tube's benchmarks take its word
    "reach_vision": "tube_vision",
    "reach_vision_calibrated": "tube_vision_calibrated",
    "reach_day": "tube_day",
    "safety": "control_rate",  # the pipeline's control rate (the CLI group `safety` is `mitigation`)
}  # the old names: refused with the new one


def benches() -> tuple[str, ...]:
    """Every benchmark, in the order they run: the stages' (run order), then those across stages."""
    from tools.stages import STAGES

    return (*(b.module for s in STAGES for b in s.benches), *ACROSS_STAGES)


def _run_one(name: str, quick: bool) -> None:
    from tools.stages import STAGES

    study = next((b for s in STAGES for b in s.benches if b.module == name and b.study), None)
    if study is not None:
        from tools.bench import study_bench

        study_bench.measure(study, quick=quick)
    else:
        importlib.import_module(f"tools.bench.{name}").run(quick=quick)


def main(argv: list[str] | None = None) -> None:
    names = benches()
    parser = argparse.ArgumentParser(prog="python -m tools.bench", description=__doc__)
    parser.add_argument(
        "names", nargs="*", default=list(names), help=f"benchmarks to run: {', '.join(names)}"
    )
    parser.add_argument("--quick", action="store_true", help="fewer images per measurement")
    args = parser.parse_args(argv)
    for name in args.names:
        if name in RENAMED:
            parser.error(f"benchmark {name!r} is now {RENAMED[name]!r}")
        if name not in names:
            parser.error(f"unknown benchmark {name!r}; valid: {', '.join(names)}")
        _run_one(name, args.quick)


if __name__ == "__main__":
    main()
