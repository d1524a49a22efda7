"""Sensor benchmark: images/s of S(x, d) per condition and size, beside a bare Renderer loop, a plain
textured plane, and two worker processes.

Targets (2 cores): sensor >= 0.9x the bare loop over its own model; the full scene (the sensor, with
its lamps, exposure, haze and noise) >= 0.5x a plain textured plane rendered the same way; two
workers >= 1.7x one. The three loops run in alternating rounds and each ratio is the median of
the rounds' ratios, so a slow spell of the machine hits all three alike.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import time
from typing import Any

import numpy as np

STATES_SEED = 0


def _states(n: int) -> np.ndarray:
    rng = np.random.default_rng(STATES_SEED)
    return np.column_stack([rng.uniform(-15, 15, n), rng.uniform(100, 250, n), rng.uniform(-30, 30, n)])


def _bare_loop(sensor: Any, states: np.ndarray, shadows: bool = True) -> int:
    """The same model and poses through bare mujoco calls: mocap, kinematics, update_scene, render.

    With ``shadows`` it also writes and uploads the shadow mesh when the heading's shadow changes,
    as drawing the same scene needs (the sensor's triangles, cached per heading); without, the
    shadow stays frozen at the last shape, the loop the README's tables quoted before 2026-12-17.
    """
    import mujoco

    from airsim.camera import shadow
    from airsim.camera.sensor import SHADOW_HEADING_STEP_CENTIDEG as STEP

    m, d, r = sensor.model, sensor.data, sensor.renderer
    body, sky = sensor._aircraft_mocap, sensor._shadow_mocap  # noqa: SLF001
    mesh = sensor._shadow_meshes[sensor._shadow_front]  # noqa: SLF001
    va = m.mesh_vertadr[mesh]
    sun = sensor._lighting.sun_dir  # noqa: SLF001
    draw_shadow = shadows and sensor._shadows_on  # noqa: SLF001
    last = None
    for px, py, th in states:
        d.mocap_pos[body] = d.mocap_pos[sky] = (-px, py, 0.0)
        d.mocap_quat[body] = (math.cos(math.radians(th) / 2), 0, 0, math.sin(math.radians(th) / 2))
        key = round(th * 100 / STEP) * STEP
        if draw_shadow and key != last:
            tris = shadow.triangles(key, sun)
            m.mesh_vert[va : va + 3 * len(tris)] = tris.reshape(-1, 3)
            mujoco.mjr_uploadMesh(m, r._mjr_context, mesh)  # noqa: SLF001
            last = key
        mujoco.mj_kinematics(m, d)
        mujoco.mj_camlight(m, d)
        r.update_scene(d, camera=sensor._cam, scene_option=sensor._option)  # noqa: SLF001
        r.render()
    return len(states)


def _plain_plane(resolution: tuple[int, int], states: np.ndarray) -> tuple[Any, Any]:
    """A plain plane with the same airfield texture, one light, the same camera: the floor of any scene's cost."""
    import mujoco

    from airsim.camera import config as cam_mod
    from airsim.world.painter import LATERAL_HALF_M, map_frame, paint_runway
    from airsim.world.runways import runway

    spec_r = runway("KMWH")
    cam = cam_mod.CameraConfig(resolution=resolution)
    frame = map_frame(spec_r)
    img = paint_runway(spec_r)
    spec = mujoco.MjSpec()
    spec.visual.global_.offwidth, spec.visual.global_.offheight = resolution
    spec.visual.quality.offsamples = 0
    tex = spec.add_texture(
        name="t", type=mujoco.mjtTexture.mjTEXTURE_2D, width=img.shape[1], height=img.shape[0], nchannel=3
    )
    tex.data = img.tobytes()
    mat = spec.add_material(name="t")
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "t"
    spec.worldbody.add_geom(
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[LATERAL_HALF_M, (frame.y1 - frame.y0) / 2, 200.0],
        pos=[0, (frame.y1 + frame.y0) / 2, 0],
        material="t",
    )
    light = spec.worldbody.add_light(pos=[0, 0, 100], dir=[0, 0.3, -1], castshadow=False)
    light.type = mujoco.mjtLightType.mjLIGHT_DIRECTIONAL
    body = spec.worldbody.add_body(name="a", mocap=True)
    body.add_camera(
        name="c", pos=[cam.right_m, cam.forward_m, cam.height_m], xyaxes=cam.xyaxes(), fovy=cam.fovy_deg
    )
    spec.stat.extent = 100.0
    spec.visual.map.znear, spec.visual.map.zfar = 0.002, 45.0
    m = spec.compile()
    d = mujoco.MjData(m)
    r = mujoco.Renderer(m, height=resolution[1], width=resolution[0])

    def go() -> int:
        for px, py, th in states:
            d.mocap_pos[0] = (-px, py, 0.0)
            d.mocap_quat[0] = (math.cos(math.radians(th) / 2), 0, 0, math.sin(math.radians(th) / 2))
            mujoco.mj_kinematics(m, d)
            mujoco.mj_camlight(m, d)
            r.update_scene(d, camera="c")
            r.render()
        return len(states)

    go()
    return go, r


def _camera_ms(sensor: Any, states: np.ndarray, cond: str) -> float:
    """Milliseconds a frame of the sensor's own image-space work (lamps, bulbs, haze, noise), on its renders."""
    imgs = sensor.render_batch(states[:20], cond)
    t = time.perf_counter()
    for img, (px, py, th) in zip(imgs, states[:20].tolist(), strict=True):
        sensor._finish(img)  # noqa: SLF001
        sensor._noise.apply(img, sensor._noise.pick((px, py, th), sensor._cond_vector))  # noqa: SLF001
    return (time.perf_counter() - t) / len(imgs) * 1e3


def _timed(fn: Any) -> float:
    """Items per second of one call of ``fn`` (which returns how many items it did)."""
    t = time.perf_counter()
    n = fn()
    return n / (time.perf_counter() - t)


def _worker(args: tuple[str, tuple[int, int], str, int]) -> float:
    """Render n images in a fresh (spawned) process; returns the render seconds."""
    runway_name, resolution, cond, n = args
    import airsim

    with airsim.Sensor(runway_name, resolution=resolution) as s:
        states = _states(n)
        s.render_batch(states[:10], cond)
        t = time.perf_counter()
        s.render_batch(states, cond)
        return time.perf_counter() - t


def run(quick: bool = False) -> dict[str, Any]:
    import airsim
    from tools.bench.common import report

    n = 60 if quick else 200
    rounds = 5 if quick else 15
    states = _states(n)
    rows: list[list[Any]] = []
    summary: dict[str, Any] = {}
    for resolution in ((360, 200), (128, 64)):
        sensor = airsim.Sensor("KMWH", resolution=resolution)
        plain_go, plain_renderer = _plain_plane(resolution, states)
        for cond in airsim.conditions():
            sensor.set_condition(cond)
            sensor.render_batch(states, cond)  # warm: shadow shapes are cached per heading after first use
            per: list[tuple[float, float, float, float]] = []
            for _ in range(rounds):  # one batch each, back to back: a slow spell hits all three
                ours = _timed(lambda: len(sensor.render_batch(states, cond)))  # noqa: B023
                bare = _timed(lambda: _bare_loop(sensor, states))  # noqa: B023
                frozen = _timed(lambda: _bare_loop(sensor, states, shadows=False))  # noqa: B023
                plain = _timed(plain_go)
                per.append((ours, bare, plain, frozen))
            ours, bare, plain, _ = (float(np.median(col)) for col in zip(*per, strict=True))
            rows.append(
                [
                    f"{resolution[0]}x{resolution[1]}",
                    cond,
                    ours,
                    bare,
                    float(np.median([o / b for o, b, _, _ in per])),
                    plain,
                    float(np.median([o / p for o, _, p, _ in per])),
                    float(np.median([o / f for o, _, _, f in per])),
                    _camera_ms(sensor, states, cond),
                ]
            )
        plain_renderer.close()
        sensor.close()
    # two worker processes (spawn) against one, same work per process
    ctx = mp.get_context("spawn")
    work = n * 2
    with ctx.Pool(1) as pool:
        t1 = pool.map(_worker, [("KMWH", (360, 200), "morning-clear", work)])
    one = work / t1[0]
    with ctx.Pool(2) as pool:
        t0 = time.perf_counter()
        t2 = pool.map(_worker, [("KMWH", (360, 200), "morning-clear", work)] * 2)
        del t0
    two = 2 * work / max(t2)
    summary = {
        "one_worker_ips": one,
        "two_workers_ips": two,
        "two_over_one": two / one,
        "min_sensor_over_bare": min(r[4] for r in rows),
        "min_sensor_over_plain": min(r[6] for r in rows),
    }
    report(
        "sensor",
        [
            "size",
            "condition",
            "sensor img/s",
            "bare loop img/s",
            "sensor/bare",
            "plain plane img/s",
            "scene/plain",
            "sensor/frozen-shadow loop",
            "camera ms/frame",
        ],
        rows,
        extra={"summary": summary},
    )
    from rich.console import Console

    Console().print(
        f"workers (360x200, morning-clear): 1 -> {one:.0f} img/s, 2 -> {two:.0f} img/s ({two / one:.2f}x)"
    )
    return summary
