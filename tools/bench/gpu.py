"""GPU check: the paper's NRT step, the CPU preset's, the controller's and the detector's training
on CUDA, and renders through EGL, beside the same unit costs on this machine's CPU.

Run where a GPU is present (``python -m tools.bench gpu``); without one it says so in a line and skips.
The unit costs are ``paper_scale``'s (the same short runs), so the two tables compare: the
paper's NRT (3 x 512, 65,536 + 65,536 points, 100,000 steps) is extrapolated from a few steps.
Writes ``runs/bench/gpu.json`` with the device's name.
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

from tools.bench.common import report


def run(quick: bool = False) -> dict[str, Any]:
    import torch

    from reachability.nrt_config import PRESETS
    from tools.bench.paper_scale import N_RENDER, _controller_cost, _detector_cost, _nrt_step, _render_rate

    if not torch.cuda.is_available():  # `make bench` runs every benchmark: this one steps aside in one line
        print("gpu: skipped, no CUDA device here (it runs where one is present; `paper_scale` costs the CPU)")
        return {}
    tmp = Path(tempfile.mkdtemp(prefix="bench-gpu-"))
    unit: dict[str, dict[str, float]] = {}
    render = _render_rate(tmp)  # MUJOCO_GL=egl renders on the GPU where its driver is present
    data = tmp / f"data{N_RENDER}"
    for device in ("cuda", "cpu"):
        u = {f"nrt_step_s[{p}]": _nrt_step(PRESETS[p], device) for p in ("cpu", "paper")}
        u["controller_s_per_image_epoch"] = _controller_cost(data, tmp / device, device)[1]
        u["detector_s_per_image_epoch"] = _detector_cost(data, device)[1]
        unit[device] = u
    rows = [
        [
            name,
            f"{unit['cpu'][name]:.4g}",
            f"{unit['cuda'][name]:.4g}",
            f"{unit['cpu'][name] / unit['cuda'][name]:.1f}x",
        ]
        for name in unit["cuda"]
    ]
    paper_h = {d: 100_000 * unit[d]["nrt_step_s[paper]"] / 3600 for d in unit}
    rows.append(
        ["paper NRT, 100,000 steps [h]", f"{paper_h['cpu']:.0f}", f"{paper_h['cuda']:.1f}", "(paper: ~2 h)"]
    )
    rows.append(["renders to disk, 2 workers [img/s]", "", f"{render:.0f}", ""])
    report(
        "gpu",
        ["unit cost [s]", "cpu", "cuda", "speed-up"],
        rows,
        extra={"device": torch.cuda.get_device_name(0), "unit_costs": unit, "render_ips": render},
    )
    return {"unit_costs": unit, "render_ips": render}
