"""Stage `controller`: train TaxiNet on the render stage's dataset, evaluate it on every condition."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from tools import headlines
from tools.report import StageResult
from tools.stages.base import Bench, Context, Stage

# the public TaxiNet dataset's conditions in our names (airsim.taxinet.recipe.TAXINET_CONDITIONS; a test
# keeps the two equal): this module stays light to import, so the CLI starts fast
TAXINET_CONDITIONS = ("morning-clear", "morning-overcast", "night-clear")


class ControllerStageConfig(BaseModel):
    """The training recipe (MSE + Adam; the default is TaxiNet, docs/controller.md) and the conditions it sees."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    arch: str = Field("taxinet", description="taxinet | cnn | tiny (TinyTaxiNet)")
    seed: int = 0
    epochs: int | None = Field(
        None, ge=1, description="default per arch (airsim.taxinet.networks.ARCHITECTURES)"
    )
    batch_size: int | None = Field(None, ge=1)
    lr: float | None = Field(None, gt=0)
    train_conditions: tuple[str, ...] = Field(
        TAXINET_CONDITIONS,
        min_length=1,
        description="conditions of the dataset it trains on (default: the public TaxiNet dataset's); the rest are unseen",
    )


def run_controller(cfg: ControllerStageConfig, ctx: Context) -> StageResult:
    """Train the controller on the rendered dataset and measure its prediction error per condition."""
    from airsim.datasets import Dataset
    from airsim.taxinet.recipe import evaluate_on_dataset, recipe, train_from_dataset
    from airsim.taxinet.training_set import dataset_features

    data = ctx.artifact("render", "dataset")
    tc = recipe(cfg.arch, seed=cfg.seed, epochs=cfg.epochs, batch_size=cfg.batch_size, lr=cfg.lr)
    feats = dataset_features(Dataset(data), cfg.arch)  # every row once: trained on and evaluated on
    path, card = train_from_dataset(
        data,
        ctx.stage_dir / "model",
        tc,
        conditions=list(cfg.train_conditions),
        overwrite=True,
        features=feats,
    )  # the stage's own folder: a rerun replaces its model
    ev = evaluate_on_dataset(path, data, figure=ctx.stage_dir / "errors.png", features=feats)
    res = StageResult(artifacts={"model": str(path.relative_to(ctx.run_dir))})
    m = card["metrics"]
    res.metrics.update(
        arch=cfg.arch,
        n_train=m["n_train"],
        val_cte_rmse_m=round(m["val_rmse"]["cte_m"], 3),
        val_he_rmse_deg=round(m["val_rmse"]["he_deg"], 3),
        constant_predictor_cte_m=round(m["baseline_rmse"]["cte_m"], 3),
        constant_predictor_he_deg=round(m["baseline_rmse"]["he_deg"], 3),
        train_seconds=round(m["seconds"], 1),
        epochs=tc.epochs,
    )
    seen = set(cfg.train_conditions)
    res.tables.append(
        (
            "validation error (held-out rows of the training conditions)",
            ["runway", "condition", "n", "CTE RMSE [m]", "HE RMSE [deg]"],
            [
                [r["runway"], r["condition"], r["n"], r["cte_rmse_m"], r["he_rmse_deg"]]
                for r in card["val_per_condition"]
            ],
        )
    )
    res.tables.append(
        (
            "prediction error on every row (training rows included for seen conditions)",
            ["runway", "condition", "seen in training", "n", "CTE RMSE [m]", "HE RMSE [deg]"],
            [
                [
                    r["runway"],
                    r["condition"],
                    r["condition"] in seen,
                    r["n"],
                    r["cte_rmse_m"],
                    r["he_rmse_deg"],
                ]
                for r in ev["per_condition"]
            ],
        )
    )
    for r in ev["per_condition"]:
        res.metrics[f"cte_rmse_m[{r['condition']}]"] = round(r["cte_rmse_m"], 3)
    res.figures.append(
        (
            "|CTE error| over (px, theta) per condition",
            str((ctx.stage_dir / "errors.png").relative_to(ctx.run_dir)),
        )
    )
    return res


STAGE = Stage(
    "controller",
    ControllerStageConfig,
    ("render",),
    run_controller,
    expected_s=26,
    headline=headlines.CONTROLLER,
    benches=(Bench("controller", "closed-loop steps/s beside the bare render rate; inference per image"),),
)
