"""The paper's Table I (percent, evening: the held-out time of day), for side-by-side tables.

Source: *Enhancing Safety and Robustness of Vision-Based Controllers via Reachability Analysis*,
Table I; copied into ``docs/paper.md`` with its setting (EfficientNet-B0, ImageNet-pretrained,
224 x 224, 30 epochs, lr 3e-4; 240K / 40K / 120K images; alpha = 0.005, qhat = 0.981).
"""

from __future__ import annotations

# (runway, cloud) -> recall, accuracy without CP; with offline CP; with online CP
TABLE_I: dict[tuple[str, str], tuple[float, float, float, float, float, float]] = {
    ("KMWH", "clear"): (98.8, 95.3, 99.5, 90.5, 99.7, 87.3),
    ("KMWH", "overcast"): (96.5, 96.9, 98.3, 94.8, 98.5, 93.5),
    ("KATL", "clear"): (99.4, 97.5, 99.9, 94.3, 99.9, 92.4),
    ("KATL", "overcast"): (99.2, 98.8, 99.8, 97.9, 99.9, 97.2),
    ("PAEI", "clear"): (98.1, 99.1, 99.2, 98.8, 99.5, 98.5),
    ("PAEI", "overcast"): (97.7, 99.0, 98.7, 98.9, 99.1, 98.7),
    ("KEWR", "clear"): (95.3, 94.9, 98.1, 89.0, 98.7, 84.8),
    ("KEWR", "overcast"): (96.7, 95.0, 98.8, 91.1, 99.3, 88.6),
    ("KSFO", "clear"): (99.4, 84.8, 99.9, 72.3, 99.9, 67.0),
    ("KSFO", "overcast"): (99.7, 82.1, 99.9, 70.1, 99.9, 64.8),
}
TABLE_I_MEAN = (98.0, 94.3, 99.2, 89.8, 99.5, 87.3)  # the paper's mean row
ALPHA = 0.005
QHAT = 0.981


def paper_row(runway: str, condition: str) -> tuple[float, ...] | None:
    """The paper's Table I row of ``runway`` at ``condition`` (``evening-clear``...), or None (not in it)."""
    time, _, cloud = condition.partition("-")
    return TABLE_I.get((runway, cloud)) if time == "evening" else None
