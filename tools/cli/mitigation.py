"""Commands of the safety pipeline: safety eval."""

from __future__ import annotations

from pathlib import Path

import typer

from tools.cli.app import MARKUP, REPORT_FILES, UserError, app, at_least, show_result

safety_app = typer.Typer(
    no_args_is_help=True,
    rich_markup_mode=MARKUP,
    help="The safety pipeline: detector + fallback against the VBC.",
)
app.add_typer(safety_app, name="safety")
app.add_typer(
    safety_app, name="mitigation", help="The same commands as `safety` (the mitigation stage's noun)."
)


@safety_app.command("eval")
def safety_eval(
    fd: Path = typer.Option(..., "--fd", help="a calibrated failure detector (workbench fd calibrate)"),
    controller: Path = typer.Option(..., "--controller", help="the VBC"),
    tube: Path = typer.Option(..., "--tube", help="the VBC's tube (workbench reach train)"),
    samples: Path = typer.Option(
        ...,
        "--samples",
        help="the VBC's policy-samples folder with its images (workbench policy sample --out)",
    ),
    out: Path = typer.Option(
        ..., "--out", help="folder for report.md, metrics.json, the pipeline tube, figures"
    ),
    iterations: int = typer.Option(1000, "--iterations", help="NRT steps of the pipeline tube"),
    verify_n: int = typer.Option(40, "--verify-n", help="pipeline rollouts per condition checking its tube"),
    calibrate_n: int = typer.Option(
        0,
        "--calibrate-n",
        help="tube-safe GPS-pipeline rollouts per condition choosing its tube's level, then --verify-n fresh "
        "ones checking it (0: not calibrated)",
    ),
    n: int = typer.Option(40, "--n", help="starts shared by the VBC and both pipelines"),
    seed: int = typer.Option(0, "--seed"),
    rate_frames: int = typer.Option(
        150, "--rate-frames", help="control steps per timing of the control rate"
    ),
    decel: float = typer.Option(
        0.25, "--decel", help="the speed fallback's deceleration [m/s^2] (paper: 0.01 m/s per frame at 25 Hz)"
    ),
    speed_verify_n: int = typer.Option(
        40,
        "--speed-verify-n",
        help="speed-pipeline rollouts per condition from its tube's safe set checking it",
    ),
    speed_calibrate_n: int = typer.Option(
        0,
        "--speed-calibrate-n",
        help="tube-safe speed-pipeline rollouts per condition choosing its tube's level first (0: level 0)",
    ),
    gps_draws: int = typer.Option(8, "--gps-draws", help="K: noisy runs per start of the GPS union tube"),
) -> None:
    """Tubes of both pipelines (GPS fallback; speed fallback, speed a 4th state) against the VBC's, rollouts
    with both fallbacks, control rates, the paper's figures beside ours."""
    from airsim.outputs import claim_output
    from tools.stages.mitigation import evaluate_pipeline

    at_least(  # every count checked before the pipeline's tube is trained
        iterations=(iterations, 1),
        verify_n=(verify_n, 1),
        calibrate_n=(calibrate_n, 0),
        n=(n, 1),
        rate_frames=(rate_frames, 1),
        speed_verify_n=(speed_verify_n, 1),
        speed_calibrate_n=(speed_calibrate_n, 0),
        gps_draws=(gps_draws, 1),
    )
    if decel <= 0:
        raise UserError(f"`--decel` must be > 0 m/s^2; got {decel:g}.")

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
    res = evaluate_pipeline(
        controller,
        fd,
        tube,
        samples,
        out,
        iterations=iterations,
        verify_n=verify_n,
        calibrate_n=calibrate_n,
        rollouts_n=n,
        seed=seed,
        rate_frames=rate_frames,
        decel_mps2=decel,
        speed_verify_n=speed_verify_n,
        speed_calibrate_n=speed_calibrate_n,
        gps_draws=gps_draws,
    )
    show_result(res, out, "safety pipeline", "mitigation")
