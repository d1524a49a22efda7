"""Safety-pipeline benchmark: control rate of the VBC alone and of the pipeline (VBC + detector every frame).

One aircraft in closed loop on KMWH at 360x200, rendering every control step, the two
policies timed side by side in interleaved repeats (alternating which goes first). The
detector's output bias is set far negative so that it never flags: the pipeline then flies
the VBC's path exactly, so both see the same renders, while still running the detector and
the GPS fallback's draw on every frame. Also the decision alone (no rendering) on the frames
of that path, and the detector alone. Target: pipeline >= 0.8x the VBC's rate (paper: 0.76x).

The VBC is ``runs/controller/controller/model`` (or ``WORKBENCH_CONTROLLER=PATH``) when it
exists, else a randomly initialised CNN; the detector is a randomly initialised ``FDNet``.
Inference time does not depend on the weights.
"""

from __future__ import annotations

import statistics
import time
from typing import Any

import numpy as np

from tools.bench.common import controller_path, report

RUNWAY, CONDITION, RESOLUTION = "KMWH", "morning-clear", (360, 200)
START = np.array([[2.0, 110.0, 5.0]])  # (1, 3): near the centreline, a 10 s path stays on the runway
TARGET, PAPER = 0.8, 0.76


def _controller() -> tuple[Any, str]:
    import torch

    from airsim.taxinet import VisionController, build, load

    path = controller_path()
    if path.with_suffix(".pt").is_file():
        return load(path), f"saved controller {path}"
    torch.manual_seed(0)
    return VisionController(build("cnn")), "randomly initialised cnn (no saved controller)"


def _never_flagging_detector() -> Any:
    import torch

    from safety.detector import DetectorNet as FDNet
    from safety.detector import FailureDetector

    torch.manual_seed(0)
    net = FDNet()
    with torch.no_grad():
        last = net.body[-1]
        assert isinstance(last, torch.nn.Linear)
        last.bias.fill_(-1e3)  # sigma ~ 0: same cost, never flags
    return FailureDetector(net)


def _hz(fn: Any, steps: int) -> float:
    t = time.perf_counter()
    fn()
    return steps / (time.perf_counter() - t)


def _loop_rates(
    policies: dict[str, Any], horizon: float, repeats: int
) -> tuple[dict[str, list[float]], bool, Any]:
    """Closed-loop steps/s of each policy in interleaved repeats on one renderer, whether their paths were the
    same, and the VBC's path with its frames (for the decision-only timings)."""
    import airsim
    from airsim.loop import rollout

    with airsim.Sensor(RUNWAY, resolution=RESOLUTION) as sensor:
        kw: dict[str, Any] = {"horizon": horizon, "sensor": sensor}
        for p in policies.values():  # warm up: first render, first inference
            rollout.run(p, RUNWAY, CONDITION, START, horizon=0.5, sensor=sensor)
        loop: dict[str, list[float]] = {k: [] for k in policies}
        paths: dict[str, np.ndarray] = {}
        for r in range(repeats):
            for name in list(policies)[:: 1 if r % 2 == 0 else -1]:
                t = time.perf_counter()
                traj = rollout.run(policies[name], RUNWAY, CONDITION, START, **kw)
                secs = time.perf_counter() - t
                loop[name].append(int(np.isfinite(traj.controls).sum()) / secs)
                paths[name] = traj.states
        same_path = bool(np.array_equal(paths["vbc"], paths["pipeline"], equal_nan=True))
        frames_traj = rollout.run(policies["vbc"], RUNWAY, CONDITION, START, keep_frames=True, **kw)
    return loop, same_path, frames_traj


def _decide_rates(
    calls: dict[str, Any], frames_traj: Any, repeats: int
) -> tuple[dict[str, list[float]], int]:
    """Decisions/s of each ``calls[name](states, frames)`` over the frames of one path, one frame a call, in
    interleaved repeats; and the number of frames."""
    assert frames_traj.frames is not None
    live = np.isfinite(frames_traj.controls[0])
    frames, states = frames_traj.frames[0, live], frames_traj.states[0, live]  # (K, H, W, 3), (K, 3)
    k = len(frames)

    def per_frame(fn: Any) -> Any:
        return lambda: [fn(states[i : i + 1], frames[i : i + 1]) for i in range(k)]

    decide: dict[str, list[float]] = {name: [] for name in calls}
    for r in range(repeats):
        for name in list(calls)[:: 1 if r % 2 == 0 else -1]:
            decide[name].append(_hz(per_frame(calls[name]), k))
    return decide, k


def run(quick: bool = False) -> dict[str, Any]:
    """The benchmark (``quick``: a smoke-size run), the steps as the module docstring lists them; returns the
    JSON it writes."""
    import torch

    from safety.mitigation import GPSFallback, SafetyPipeline

    torch.set_num_threads(1)  # one aircraft: batch-1 inference; a second thread only waits on a shared core
    vbc, source = _controller()
    detector = _never_flagging_detector()
    pipe = SafetyPipeline(vbc, detector, GPSFallback(seed=0))
    horizon = 3.0 if quick else 10.0
    repeats = 3 if quick else 7
    loop, same_path, frames_traj = _loop_rates({"vbc": vbc, "pipeline": pipe}, horizon, repeats)
    calls = {"vbc": vbc.act, "pipeline": pipe.decide, "detector": lambda s, f: detector.flag(f)}
    decide, k = _decide_rates(calls, frames_traj, repeats)
    med = {f"loop[{n}]": statistics.median(v) for n, v in loop.items()}
    med.update({f"decide[{n}]": statistics.median(v) for n, v in decide.items()})
    loop_ratio = med["loop[pipeline]"] / med["loop[vbc]"]
    decide_ratio = med["decide[pipeline]"] / med["decide[vbc]"]
    rows: list[list[Any]] = [
        ["closed loop (render + decide), 1 aircraft", med["loop[vbc]"], med["loop[pipeline]"], loop_ratio],
        ["decision only (same frames, no render)", med["decide[vbc]"], med["decide[pipeline]"], decide_ratio],
        ["detector alone (flag one frame)", float("nan"), med["decide[detector]"], float("nan")],
    ]
    summary: dict[str, Any] = {
        "loop_hz_vbc": med["loop[vbc]"],
        "loop_hz_pipeline": med["loop[pipeline]"],
        "loop_ratio": loop_ratio,
        "decide_hz_vbc": med["decide[vbc]"],
        "decide_hz_pipeline": med["decide[pipeline]"],
        "decide_ratio": decide_ratio,
        "detector_hz": med["decide[detector]"],
        "target_ratio": TARGET,
        "paper_ratio": PAPER,
        "same_path": same_path,
        "controller": source,
        "detector": "randomly initialised FDNet (never flags; inference time does not depend on weights)",
        "resolution": list(RESOLUTION),
        "horizon_s": horizon,
        "repeats": repeats,
        "steps_per_repeat": k,
        "torch_threads": torch.get_num_threads(),
        "all_rates_hz": {"loop": loop, "decide": decide},
    }
    report(
        "control_rate",
        ["measurement", "VBC Hz", "pipeline Hz", "pipeline/VBC"],
        rows,
        extra={"summary": summary},
    )
    from rich.console import Console

    Console().print(
        f"controller: {source}; detector: random FDNet (inference time does not depend on weights); "
        f"same path and renders: {same_path}; target >= {TARGET}x (paper {PAPER}x): "
        f"closed loop {loop_ratio:.2f}x"
    )
    return summary
