"""The speed pipeline's tube: speed as a fourth state (the speed fallback brakes), over (px, py, theta, v).

``pipeline`` holds the sampled speed pipeline and its exact reference by simulation, ``nrt`` the
four-state NRT trained like the three-state one.
"""

from reachability.speed.nrt import SpeedTube, train_speed
from reachability.speed.pipeline import SpeedFlowBRT, SpeedPolicy

__all__ = ["SpeedFlowBRT", "SpeedPolicy", "SpeedTube", "train_speed"]
