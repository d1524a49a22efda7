"""The retraining workflow: retrain over seeds, calibrate every tube, fly the comparisons; a typed result.

```python
cfg = RetrainingConfig(n=300, repeats=3)
res = run_retraining(cfg, RetrainingInputs(controller, tube_dir, samples_dir), "runs/retrain")
res.tube_changes("night-clear", 1, calibrated=True)    # % per seed, against the same seed's baseline
```

The rollouts of the first calibration phase (every tube's ``calibrate_n`` tube-safe starts),
the shared starts of every controller and the true-state probe of the common frames fly on one
process pool; the calibrated tubes' ``verify_n`` fresh starts on a second.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from reachability import PolicySamples
from safety.retrain_eval import comparison_jobs, flown_by_key, frame_errors, frame_jobs
from safety.retraining.calibration import TubeGroup, calibrate_groups
from safety.retraining.config import RetrainingConfig
from safety.retraining.result import RetrainingResult
from safety.retraining.seeds import retrain_seeds


@dataclass(frozen=True)
class RetrainingInputs:
    """The original: its saved controller, its NRT, its policy samples and, where kept, the grid renders they were taken on
    (None: the renders the samples kept, else made again from their states, bit for bit the same)."""

    controller: Path
    tube: Path
    samples: Path
    images: Path | None = None


def run_retraining(cfg: RetrainingConfig, inputs: RetrainingInputs, out: str | Path) -> RetrainingResult:
    """Retrain over ``cfg.seeds()`` (``cfg.rounds`` each) into ``out``, with baselines over the same seeds, every
    tube calibrated, each network's error on common frames and each controller's failures from shared starts."""
    out = Path(out)
    samples = PolicySamples.load(inputs.samples)
    seconds: dict[str, float] = {}
    t0 = time.perf_counter()
    runs, baselines, seconds["nrts"] = retrain_seeds(
        cfg, inputs.controller, inputs.tube, inputs.samples, inputs.images, out
    )
    seconds["retrain"] = time.perf_counter() - t0 - seconds["nrts"]
    t0 = time.perf_counter()
    runways = (samples.domain.runway, cfg.test_runway)
    horizon = samples.domain.horizon_s
    models = [inputs.controller, *(r.model for r in runs)]
    flights = comparison_jobs(models, runways, cfg.conditions, cfg.trajectories, cfg.seed, horizon)
    probes = frame_jobs(models, runways, cfg.conditions, cfg.error_trajectories, cfg.seed, horizon)
    groups = [
        TubeGroup(str(inputs.controller), tuple(baselines[s] for s in cfg.seeds())),
        *(TubeGroup(str(r.model), (r.tube,)) for r in runs),
    ]
    conds = list(samples.condition_names)
    cals, extra = calibrate_groups(
        groups,
        conds,
        cfg.calibrate_n,
        cfg.verify_n,
        cfg.seed + 1,
        cfg.workers,
        alongside=[*flights.values(), *probes.values()],
    )
    seconds["rollouts"] = time.perf_counter() - t0
    return RetrainingResult(
        config=cfg,
        conditions=conds,
        runways=runways,
        samples=samples,
        runs=runs,
        baselines=baselines,
        calibrated=[c[0] for c in cals[1:]],
        baseline_calibrated=dict(zip(cfg.seeds(), cals[0], strict=True)),
        frames=frame_errors({k: cfg.error_trajectories for k in probes}, extra[len(flights) :]),
        flown=flown_by_key(flights, extra[: len(flights)]),
        seconds=seconds,
    )
