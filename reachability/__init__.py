"""Reachable tubes of a sampled closed-loop policy: DeepReach NRTs, a grid reference, queries, verification.

```python
samples = reachability.sample_state_policy(policy, "KMWH", ["morning-clear"])   # or PolicySamples(...)
tube = reachability.train(samples, reachability.TrainConfig())                 # the NRT
ref = reachability.flow_brt(samples)                                            # the exact reference
grid = reachability.grid_brt(samples)                                           # the grid reference
tube.compare(ref, "morning-clear")                                              # iou, false_safe, ...
truth = reachability.verify(tube, policy, conditions=["morning-clear"], n=1000) # rollouts from safe starts
reachability.rescore(ref, truth)                                                # another tube, same rollouts
speed = reachability.SpeedPolicy.from_samples(samples, flags, decel_mps2=0.25)  # speed as a 4th state
reachability.SpeedFlowBRT(speed); reachability.train_speed(speed)               # its reference and NRT
```
"""

from reachability.deepreach import train
from reachability.domain import ConditionTable, Domain
from reachability.hjb import hjb_residual, nrt_loss
from reachability.nrt_config import PRESETS, TrainConfig, config_of
from reachability.policy_field import PolicyField
from reachability.references.exact import FlowBRT, flow_brt
from reachability.references.grid_solver import GridBRT, grid_brt
from reachability.rollout_targets import RolloutTargets
from reachability.samples import PolicySamples, sample_state_policy
from reachability.sets import LevelSet, ReachableSet
from reachability.speed.nrt import SpeedTube, train_speed
from reachability.speed.pipeline import SpeedFlowBRT, SpeedPolicy
from reachability.stats import clopper_pearson, clopper_pearson_upper
from reachability.tube import Tube
from reachability.verify import ConditionCheck, Verification, calibrated_levels, rescore, verify

__all__ = [
    "PRESETS",
    "ConditionCheck",
    "ConditionTable",
    "Domain",
    "FlowBRT",
    "GridBRT",
    "LevelSet",
    "PolicyField",
    "PolicySamples",
    "ReachableSet",
    "RolloutTargets",
    "SpeedFlowBRT",
    "SpeedPolicy",
    "SpeedTube",
    "TrainConfig",
    "Tube",
    "Verification",
    "calibrated_levels",
    "clopper_pearson",
    "clopper_pearson_upper",
    "config_of",
    "flow_brt",
    "grid_brt",
    "hjb_residual",
    "nrt_loss",
    "rescore",
    "sample_state_policy",
    "train",
    "train_speed",
    "verify",
]
