"""Stage `detector`: the detector workflow (``safety.detector.run_workflow``: data from the tubes, the detector,
its conformal threshold, Table I, the baselines) at the study's config, and its report (``tools.detector_report``)."""

from __future__ import annotations

from pathlib import Path

from pydantic import Field

from safety.detector.config import DetectorConfig
from safety.detector.data import SplitSpec
from tools import headlines
from tools.report import StageResult
from tools.stages.base import Bench, Context, Stage


class DetectorStageConfig(DetectorConfig):
    """The detector workflow's config (``safety.detector.DetectorConfig``), plus the tubes of other runways."""

    extra_tubes: tuple[str, ...] = Field(
        (), description="tube folders of other runways (the tube stage gives one runway's)"
    )
    student: bool = Field(
        False,
        description="also the ImageNet EfficientNet-Lite0 teacher on the same frames and its distilled compact "
        "student, each calibrated, in a table beside the default (the [pretrained] extra; skipped with a note without it)",
    )
    student_extra: SplitSpec | None = Field(
        None,
        description="unlabelled renders the student also fits the teacher's scores on (runways x conditions, n "
        "uniform on-runway states per runway; no tube needed); None: the training frames alone",
    )


def run_detector(cfg: DetectorStageConfig, ctx: Context) -> StageResult:
    """Render and label the splits, train and calibrate the detector, evaluate it and the baselines."""
    from safety.detector.workflow import run_workflow
    from tools.detector_report import detector_report

    tubes = [str(ctx.artifact("tube", "tube")), *cfg.extra_tubes]
    run = run_workflow(tubes, ctx.stage_dir, cfg, controller=ctx.artifact("controller", "model"))
    res = detector_report(run.evaluation, ctx.stage_dir)
    res.figures = [(t, str(Path(f).relative_to(ctx.run_dir))) for t, f in res.figures]
    path, th, tr = run.detector_path, run.threshold, run.training
    res.artifacts.update(
        detector=str(path.relative_to(ctx.run_dir)),
        data=str(run.data.path.relative_to(ctx.run_dir)),
    )
    res.metrics.update(
        train_images=tr["n_train"],
        train_failure_share=round(tr["failure_share"], 3),
        train_seconds=round(tr["seconds"], 1),
        threshold=round(th.threshold, 4),
    )
    res.notes.append(
        f"Detector card: {path.with_suffix('.json').relative_to(ctx.run_dir)} (threshold {th.threshold:.4f}, "
        f"n = {th.n}, k = {th.k}, qhat = {th.qhat:.4f}, alpha = {th.alpha:g})."
    )
    if cfg.student:
        from tools.stages.detector_student import teacher_and_student

        teacher_and_student(cfg, run, ctx, res)
    return res


STAGE = Stage(
    "detector",
    DetectorStageConfig,
    ("tube", "controller"),
    run_detector,
    expected_s=117,
    headline=headlines.DETECTOR,
    benches=(
        Bench("detector", "the paper's sizes: 240K train / 40K calibration / 120K test images, Table I"),
        Bench("detector_search", "detector variants on the `detector` benchmark's data, within the rate"),
        Bench(
            "detector_pretrained", "the compact detector against a pretrained EfficientNet-Lite0, at CPU size"
        ),
        Bench(
            "detector_runways",
            "the same three detectors on the paper's protocol: three training runways, six at evening",
        ),
        Bench(
            "detector_history",
            "the single-frame detector beside one that sees the controller's last estimates",
        ),
    ),
)
