"""Commands of the safety pipeline: `workbench mitigation eval` (`workbench safety` is its deprecated alias).

The options are the fields of ``safety.mitigation.PipelineEvalConfig``, one each, with its
defaults (read from the config only when a command runs or a help page is shown, so the CLI
starts without torch) and its descriptions; a test keeps every option equal to its field.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import typer

from tools.cli.app import MARKUP, REPORT_FILES, UserError, app, show_result

mitigation_app = typer.Typer(
    no_args_is_help=True,
    rich_markup_mode=MARKUP,
    help="The safety pipeline (detector + fallback) against the VBC.",
)
app.add_typer(mitigation_app, name="mitigation")
safety_app = typer.Typer(  # the old name, for one release: it works, and says so
    no_args_is_help=True,
    rich_markup_mode=MARKUP,
    help="Deprecated: use `workbench mitigation` (this name goes in the next release).",
)
app.add_typer(safety_app, name="safety", hidden=True)
DEPRECATED = (
    "warning: `workbench safety` is deprecated and goes in the next release; use `workbench mitigation`."
)

FLAGS = {"rollouts_n": "--n", "decel_mps2": "--decel"}  # the options not named after their field


def flag(field: str) -> str:
    """The option of a config field: ``verify_n`` -> ``--verify-n`` (``FLAGS`` for the exceptions)."""
    return FLAGS.get(field, "--" + field.replace("_", "-"))


class FieldDefault:
    """A ``PipelineEvalConfig`` field's default, read only when needed (a run or a help page shows its value)."""

    def __init__(self, field: str) -> None:
        self.field = field

    def __call__(self) -> Any:
        from safety.mitigation import PipelineEvalConfig

        return PipelineEvalConfig.model_fields[self.field].default

    def __str__(self) -> str:
        return str(self())


@safety_app.callback()
def _deprecated() -> None:
    """The alias's one line on stderr before its command runs."""
    print(DEPRECATED, file=sys.stderr)


def _option(field: str, help: str) -> Any:
    return typer.Option(FieldDefault(field), flag(field), help=help)


def _tube_option(field: str, help: str) -> Any:  # default None: the VBC tube's own value
    return typer.Option(None, flag(field), help=help, show_default=False)


def mitigation_eval(
    fd: Path = typer.Option(..., "--fd", help="a calibrated failure detector (workbench fd calibrate)"),
    controller: Path = typer.Option(..., "--controller", help="the VBC"),
    tube: Path = typer.Option(..., "--tube", help="the VBC's tube (workbench tube train)"),
    samples: Path = typer.Option(
        ...,
        "--samples",
        help="the VBC's policy-samples folder (workbench policy sample --out; frames not kept are rendered again)",
    ),
    out: Path = typer.Option(
        ..., "--out", help="folder for report.md, metrics.json, the pipeline tube, figures"
    ),
    hidden: int | None = _tube_option("hidden", "the pipeline tube's NRT width (default: the VBC tube's)"),
    iterations: int | None = _tube_option(
        "iterations", "NRT steps of the pipeline tubes (default: the VBC tube's)"
    ),
    lr: float | None = _tube_option("lr", "their learning rate (default: the VBC tube's)"),
    verify_n: int = _option("verify_n", "GPS-pipeline rollouts per condition checking its tube"),
    calibrate_n: int = _option(
        "calibrate_n",
        "M: tube-safe GPS-pipeline rollouts per condition choosing its tube's level, then verify_n "
        "fresh ones from {V > level} checking it (0: no calibration; the summary then has no GPS tube row)",
    ),
    rollouts_n: int = _option("rollouts_n", "starts shared by the VBC and both pipelines"),
    rate_frames: int = _option("rate_frames", "control steps per timing of the control rate"),
    decel_mps2: float = _option(
        "decel_mps2", "the speed fallback's deceleration [m/s^2] (paper: 0.01 m/s per frame at 25 Hz)"
    ),
    speed_verify_n: int = _option(
        "speed_verify_n",
        "N: speed-pipeline rollouts per condition from the speed tube's safe set checking it",
    ),
    speed_calibrate_n: int = _option(
        "speed_calibrate_n",
        "M: tube-safe speed-pipeline rollouts per condition choosing its level first (0: level 0)",
    ),
    gps_draws: int = _option("gps_draws", "K: noisy runs per start of the GPS pipeline's union tube"),
    seed: int = _option("seed", "seed of the fallback's noise, the NRTs, the rollouts' starts"),
) -> None:
    """Tubes of both pipelines (GPS fallback; speed fallback, speed a 4th state) against the VBC's, rollouts
    with both fallbacks, control rates, the paper's figures beside ours."""
    settings = {k: v for k, v in locals().items() if k not in ("fd", "controller", "tube", "samples", "out")}
    cfg = config(**settings)  # every value checked before the pipeline's tube is trained
    from airsim.infra.outputs import claim_output
    from safety.mitigation import evaluate_pipeline
    from tools.mitigation_report import mitigation_report

    claim_output(
        out,
        "report",
        allowed=(
            *REPORT_FILES,
            "pipeline_samples",
            "pipeline_tube",
            "pipeline_verification",
            "speed_*",
            "paths_*",
        ),
    )
    ev = evaluate_pipeline(controller, fd, tube, samples, out, cfg)
    show_result(mitigation_report(ev), out, "safety pipeline", "mitigation")


def config(**settings: Any) -> Any:
    """The ``PipelineEvalConfig`` of the options, or a one-line ``UserError`` naming the option and its rule."""
    from pydantic import ValidationError

    from safety.mitigation import PipelineEvalConfig

    try:
        return PipelineEvalConfig(**settings)
    except ValidationError as err:
        e = err.errors()[0]
        where, bound = flag(str(e["loc"][0])), e.get("ctx") or {}
        for key, rule in (("ge", ">="), ("gt", ">")):
            if key in bound:
                raise UserError(f"`{where}` must be {rule} {bound[key]:g}; got {e['input']}.") from None
        raise UserError(f"`{where}` {e['msg']}; got {e['input']!r}.") from None


mitigation_app.command("eval")(mitigation_eval)
safety_app.command("eval")(mitigation_eval)
