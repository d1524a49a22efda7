"""The retraining workflow's one config: what is mined, how the controller is retrained, how the result is judged."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from airsim.infra import defaults
from safety.retrain import PAPER_CONDITIONS


class RetrainingConfig(BaseModel):
    """Incremental retraining over seeds (paper §VI: KMWH, morning and night, clear) and how it is judged.

    The study file's ``[retrain]`` table, the stage and ``safety.retraining.run_retraining`` share it.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    conditions: tuple[str, ...] = Field(
        PAPER_CONDITIONS, min_length=1, description="conditions whose failures are mined"
    )
    n: int = Field(1000, ge=1, description="failure states mined per condition")
    share: float = Field(0.3, gt=0, lt=1, description="mined images' share of the retraining set")
    epochs: int | None = Field(
        None, ge=1, description="epochs of retraining (default: the original recipe's)"
    )
    from_scratch: bool = Field(
        False, description="fresh weights (default: fine-tune the parent's, the paper)"
    )
    hidden: int | None = Field(
        None, ge=8, description="units per layer of every NRT here (default: the tube's)"
    )
    iterations: int | None = Field(None, ge=1, description="their Adam steps (default: the tube's)")
    lr: float | None = Field(None, gt=0, description="their learning rate (default: the tube's)")
    calibrate_n: int = Field(
        10,
        ge=1,
        description="M: tube-safe rollouts per condition that choose each tube's level (retrained and baseline)",
    )
    verify_n: int = Field(
        10,
        ge=1,
        description="N: fresh tube-safe rollouts per condition from {V > level} that verify each calibrated tube",
    )
    test_runway: str = Field("KATL", description="a runway never trained on, for the trajectories")
    trajectories: int = Field(
        40, ge=1, description="shared starts per runway of every controller's closed loop (failures)"
    )
    error_trajectories: int = Field(
        125,
        ge=1,
        description="true-state trajectories per runway whose frames every network's prediction error is "
        "measured on (paper: 125)",
    )
    seed: int = Field(0, description="the first seed: its controller and tube are the workflow's artifacts")
    repeats: int = Field(3, ge=1, description="retrainings with seeds seed, seed + 1, ... (means and spread)")
    rounds: int = Field(
        1,
        ge=1,
        le=3,
        description="iterations per seed: round k mines the tube of round k-1's controller (paper: 1)",
    )
    workers: int = Field(
        defaults.WORKERS, ge=0, description="processes for renders and rollouts (0: this one)"
    )

    def seeds(self) -> list[int]:
        """The retraining seeds: ``seed``, ``seed + 1``, ..., ``repeats`` of them."""
        return list(range(self.seed, self.seed + self.repeats))
