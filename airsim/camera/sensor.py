"""The sensor S(x, d): offscreen MuJoCo rendering of the wing camera for a state and a condition.

One ``Sensor`` holds one compiled scene and one reused ``mujoco.Renderer``. A condition
is applied by writing model fields (light, fog, material emission) and re-uploading the
small sky texture, never by recompiling; the aircraft and its shadow are mocap bodies.

What the camera adds (airsim.camera.imaging, airsim.camera.aircraft_lights): the exposure gain and the
tone curve are folded into the lights and textures; the aircraft's lamps' pool and the haze
are laid on in image space (airsim.camera.finishing); then seeded noise.

``without`` removes scene elements (airsim.camera.elements) for a counterfactual render:
painted and lit ones are left out of the scene built from the spec, and the camera's own
(the aircraft's shadow, the taxi light's pool, the sky's gradient) out of the image.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable

import mujoco
import numpy as np

from airsim.camera import gl, imaging, names, shadow
from airsim.camera.config import CameraConfig
from airsim.camera.elements import CAMERA, elements
from airsim.camera.finishing import LIT_CAP, Finish, camera_value
from airsim.camera.scene import NIGHT_GROUP, SHADOW_GROUPS, SHADOW_MAX_TRIANGLES, Scene, build
from airsim.infra import defaults
from airsim.infra.errors import InputError
from airsim.world.conditions import Condition, Lighting, condition, lighting
from airsim.world.runways import RunwaySpec, runway

log = logging.getLogger(__name__)


SHADOW_HEADING_STEP_CENTIDEG = (
    25  # the shadow's heading is rounded to 0.25 deg (6 cm at the tip of a 15 m shadow)
)


def _shadow_heading_key(theta_deg: float | np.ndarray) -> np.ndarray:
    """Heading rounded to the shadow's step, in 0.01 deg."""
    step = SHADOW_HEADING_STEP_CENTIDEG
    return np.round(np.asarray(theta_deg) * 100 / step).astype(np.int64) * step


def as_states(states: Iterable[float] | Iterable[Iterable[float]] | np.ndarray) -> np.ndarray:
    """Validate states as an (N, 3) float64 array of (px [m], py [m], theta [deg])."""
    arr = np.asarray(states, np.float64)
    if arr.ndim == 1:
        arr = arr[None]
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise InputError(f"states must be (px, py, theta_deg) rows, shape (N, 3); got shape {arr.shape}.")
    if not np.isfinite(arr).all():
        bad = np.argwhere(~np.isfinite(arr).all(axis=1)).ravel()[:5].tolist()
        raise InputError(f"states must be finite; rows {bad} hold NaN or inf.")
    return arr


def _build(spec: RunwaySpec, camera: CameraConfig, in_scene: frozenset[str]) -> Scene:
    """The scene of the spec; with painted or lit elements left out when ``in_scene`` names some."""
    if not in_scene:
        return build(spec, camera)
    return build(spec, camera, without=in_scene)  # type: ignore[call-arg,unused-ignore]


class Sensor:
    """Renders the wing camera of an aircraft on ``runway``: ``render(state, condition) -> (H, W, 3) uint8``.

    ``camera`` holds the pose, the image size, the exposure and noise, and the aircraft's lamps;
    ``seed`` seeds the noise (a dataset renders with its own seed, rollouts with 0); ``without``
    names scene elements to leave out (airsim.camera.elements.ELEMENTS; empty: the scene as it is).
    """

    def __init__(
        self,
        runway_name: str | RunwaySpec = defaults.RUNWAY,
        resolution: tuple[int, int] | None = None,
        camera: CameraConfig | None = None,
        seed: int = 0,
        without: Iterable[str] = frozenset(),
    ) -> None:
        spec = runway_name if isinstance(runway_name, RunwaySpec) else runway(runway_name)
        camera = camera or CameraConfig()
        if resolution is not None:
            camera = camera.model_copy(update={"resolution": tuple(resolution)})
            CameraConfig.model_validate(camera.model_dump())
        self.without = elements(without)
        self.scene: Scene = _build(spec, camera, self.without - set(CAMERA))
        self.model = self.scene.model
        self.data = mujoco.MjData(self.model)
        w, h = camera.resolution
        try:
            self.renderer = mujoco.Renderer(self.model, height=h, width=w)
        except Exception as err:  # no usable GL backend: one line naming the fix
            raise gl.GLBackendError(gl.import_error_message(err)) from None
        self.gl_renderer = gl.renderer_string()
        log.info(
            "sensor %s %dx%d: MUJOCO_GL=%s, GL_RENDERER=%s", spec.name, w, h, gl.backend(), self.gl_renderer
        )
        flags = self.renderer.scene.flags
        for flag in ("mjRND_FOG", "mjRND_HAZE", "mjRND_SHADOW", "mjRND_REFLECTION", "mjRND_SKYBOX"):
            flags[getattr(mujoco.mjtRndFlag, flag)] = (
                False  # sky, haze and shadow are drawn our own, cheaper way
            )
        m = self.model
        ids = lambda kind, name: mujoco.mj_name2id(m, kind, name)  # noqa: E731
        self._cam = ids(mujoco.mjtObj.mjOBJ_CAMERA, names.WING_CAMERA)
        self._sun = ids(mujoco.mjtObj.mjOBJ_LIGHT, names.SUN)
        self._aircraft_mocap = m.body_mocapid[ids(mujoco.mjtObj.mjOBJ_BODY, names.AIRCRAFT_BODY)]
        self._shadow_mocap = m.body_mocapid[ids(mujoco.mjtObj.mjOBJ_BODY, names.SHADOW_BODY)]
        self._shadow_meshes = [ids(mujoco.mjtObj.mjOBJ_MESH, n) for n in names.SHADOW_MESHES]
        self._shadow_front = 0  # which of the two shadow meshes is drawn
        self._shadow_used = [SHADOW_MAX_TRIANGLES, SHADOW_MAX_TRIANGLES]  # triangles written in each
        self._shadow_mat = ids(mujoco.mjtObj.mjOBJ_MATERIAL, names.SHADOW_MESH)
        self._sky = ids(mujoco.mjtObj.mjOBJ_TEXTURE, names.SKY_TEXTURE)
        self._lamp = ids(mujoco.mjtObj.mjOBJ_MATERIAL, names.RUNWAY_LIGHTS)
        self._halo = ids(mujoco.mjtObj.mjOBJ_MATERIAL, names.LIGHT_HALOS)
        adr = int(m.tex_adr[self._sky])
        self._sky_slice = slice(adr, adr + int(m.tex_width[self._sky] * m.tex_height[self._sky] * 3))
        m.vis.headlight.active = 0
        self._option = mujoco.MjvOption()
        self._condition: Condition | None = None
        self._lighting: Lighting | None = None
        self._shadow_key: tuple[int, tuple[float, float, float]] | None = None
        self._shadows_on = False
        cam = self.scene.camera
        self.finish = Finish(cam)  # the image-space pool, glow and haze
        # (pixel index, albedo) of the metered ground, measured at the first auto-exposed condition
        self._meter: tuple[np.ndarray, np.ndarray] | None = None
        self.gain = 1.0  # the exposure gain of the current condition
        self.lamp_levels: dict[str, float] = {"taxi": 0.0, "landing": 0.0}
        self.seed = imaging.check_seed(seed)
        self._noise = imaging.NoiseBank(cam.resolution, self.seed)
        self._cond_vector = np.zeros(2, np.float32)

    @property
    def lit_pool_fraction(self) -> float:
        """Of the ground pixels, those lit mostly by the lamps under the current condition."""
        return self.finish.lit_pool_fraction

    def share_exposure(self, other: Sensor) -> None:
        """Meter the exposure on ``other``'s scene, so that a counterfactual render differs from its only by the element.

        Auto exposure meters the ground's albedo: a marking left out would otherwise change every pixel.
        """
        if other.scene.camera.imaging.exposure == "auto" and other._meter is None:  # noqa: SLF001
            other._meter = other._meter_albedo()  # noqa: SLF001
        self._meter = other._meter  # noqa: SLF001
        self._condition = None  # the next render applies its condition at the shared exposure

    # -- conditions -------------------------------------------------------------------------
    def set_condition(self, cond: str | Condition) -> None:
        """Apply a condition's light, sky, haze, runway lights, lamps and exposure (no recompilation).

        Without the taxi light the exposure stays the one metered with it, so that only its pool goes.
        """
        c = condition(cond)
        if c == self._condition:
            return
        L = lighting(c)
        im = self.scene.camera.imaging
        m = self.model
        levels = self._lamp_levels(c, L)
        sin_e = max(0.0, -L.sun_dir[2])
        amb = np.asarray(L.ambient) * im.night_scale(L.night)  # linear light on the flat ground
        beam = np.asarray(L.sun_diffuse) * sin_e
        lit = float(np.mean(amb + beam))
        lamps = self.finish.lamp_irradiance(levels)
        self.gain = self._metered_gain(lit, lamps)
        if "taxi_light" in self.without:
            levels = {**levels, "taxi": 0.0}
            lamps = self.finish.lamp_irradiance(levels)
        self.lamp_levels = levels
        peak = float(lamps.max()) if lamps is not None else 0.0
        full, shade = camera_value(im, amb + beam + peak, self.gain), camera_value(im, amb + peak, self.gain)
        if lamps is not None:  # drawn at most LIT_CAP bright, so that bulbs stand out (BULB_LEVEL)
            cap = min(1.0, LIT_CAP / max(float(full.max()), 1e-6))
            full, shade = full * cap, shade * cap
        fixed_look = im.exposure == "fixed" and lamps is None  # today's look, to the bit
        m.light_dir[self._sun] = L.sun_dir
        m.light_diffuse[self._sun] = L.sun_diffuse if fixed_look else (full - shade) / max(sin_e, 1e-9)
        m.light_ambient[self._sun] = L.ambient if fixed_look else shade
        m.light_specular[self._sun] = (L.specular,) * 3
        self._write_sky(L)
        self._make_current()
        mujoco.mjr_uploadTexture(m, self.renderer._mjr_context, self._sky)  # noqa: SLF001 (the Renderer owns it)
        if self._lamp >= 0:
            m.mat_emission[self._lamp] = 0.15 + 0.85 * L.night
        ratio = (lit * (1 - L.shadow_alpha) + peak) / (lit + peak)  # shadowed / lit ground, linear
        m.mat_rgba[self._shadow_mat, 3] = L.shadow_alpha if fixed_look else 1 - ratio ** (1 / im.tone_gamma)
        self._option.geomgroup[NIGHT_GROUP] = L.night > 0.01
        self._shadows_on = L.shadow_alpha > 0.005 and "shadow" not in self.without
        for i, grp in enumerate(SHADOW_GROUPS):
            self._option.geomgroup[grp] = self._shadows_on and i == self._shadow_front
        self.finish.set_condition(L, lit, lamps, float(np.mean(full)), self.gain)
        self._noise.scale(im.noise_levels(self.gain))
        self._cond_vector = c.vector()
        self._condition, self._lighting = c, L

    def _lamp_levels(self, c: Condition, L: Lighting) -> dict[str, float]:
        """Brightness of each lamp: the condition's switch, else the camera's, by the sun's elevation."""
        lights = self.scene.camera.lights
        return {
            name: lights.level(getattr(c, name) or getattr(lights, name), L.sun_elevation_deg)
            for name in ("taxi", "landing")
        }

    def _metered_gain(self, lit: float, lamps: np.ndarray | None) -> float:
        """The exposure gain for a condition: airsim.camera.imaging.metered_gain over the metered ground."""
        im = self.scene.camera.imaging
        if im.exposure == "fixed":
            return 1.0
        if self._meter is None:
            self._meter = self._meter_albedo()
        pix, albedo = self._meter
        irr = lit + (lamps.ravel()[pix] if lamps is not None else np.zeros(len(pix)))
        return imaging.metered_gain(im, albedo, irr)

    def _meter_albedo(self) -> tuple[np.ndarray, np.ndarray]:
        """Pixels and albedos of the metered ground at the reference view: one render under unit ambient light."""
        m, cam = self.model, self.scene.camera
        dist = np.hypot(*(self.finish.ground_xy - np.array([cam.right_m, cam.forward_m])).transpose(2, 0, 1))
        lo, hi = imaging.METER_RANGE_M
        mask = self.finish.sees_ground & (dist >= lo) & (dist <= hi)
        mask[1::2] = False  # every other row and column is enough
        mask[:, 1::2] = False
        saved = (m.light_ambient[self._sun].copy(), m.light_diffuse[self._sun].copy())
        m.light_ambient[self._sun], m.light_diffuse[self._sun] = 1.0, 0.0
        option = mujoco.MjvOption()
        for grp in (NIGHT_GROUP, *SHADOW_GROUPS):
            option.geomgroup[grp] = False
        px, py, th = imaging.METER_STATE
        half = math.radians(th) / 2
        self.data.mocap_pos[self._aircraft_mocap] = self.data.mocap_pos[self._shadow_mocap] = (-px, py, 0.0)
        self.data.mocap_quat[self._aircraft_mocap] = (math.cos(half), 0.0, 0.0, math.sin(half))
        mujoco.mj_kinematics(m, self.data)
        mujoco.mj_camlight(m, self.data)
        self.renderer.update_scene(self.data, camera=self._cam, scene_option=option)
        img = self.renderer.render().astype(np.float64) / 255.0
        m.light_ambient[self._sun], m.light_diffuse[self._sun] = saved
        albedo = img.mean(axis=2) ** self.scene.camera.imaging.tone_gamma  # textures hold a^(1/gamma)
        pix = np.flatnonzero(mask)
        return pix, albedo.ravel()[pix]

    def _write_sky(self, L: Lighting) -> None:
        """Fill the sky texture: the horizon (haze) colour up to the horizon, then toward the zenith colour."""
        rows = self.model.tex_height[self._sky]
        elev = (np.arange(rows) + 0.5) / rows * 100.0 - 10.0  # row r holds elevation sky_row^-1(r)
        t = np.clip(elev / 60.0, 0.0, 1.0) ** 0.6
        top, hor = np.asarray(L.sky_top, np.float32), np.asarray(L.sky_horizon, np.float32)
        col = hor + t[:, None] * (top - hor)  # (rows, 3)
        if "sky" in self.without:  # no gradient, no horizon: one neutral grey of the sky's mean brightness
            col = np.full_like(col, float(col.mean()))
        im = self.scene.camera.imaging
        if im.exposure == "auto":
            col = imaging.tone(im, col * im.night_scale(L.night), self.gain).astype(np.float32)
        img = np.repeat(col[:, None, :], 2, axis=1)  # texture row r holds v = (r + 0.5) / rows
        self.model.tex_data[self._sky_slice] = np.clip(img * 255 + 0.5, 0, 255).astype(np.uint8).ravel()

    # -- pose -------------------------------------------------------------------------------
    def _place(self, px: float, py: float, theta_deg: float) -> None:
        d = self.data
        half = math.radians(theta_deg) / 2
        d.mocap_pos[self._aircraft_mocap] = (-px, py, 0.0)  # px is positive to the left; world x to the right
        d.mocap_quat[self._aircraft_mocap] = (math.cos(half), 0.0, 0.0, math.sin(half))
        d.mocap_pos[self._shadow_mocap] = (-px, py, 0.0)
        assert self._lighting is not None
        if self._lighting.shadow_alpha > 0 and "shadow" not in self.without:
            step = SHADOW_HEADING_STEP_CENTIDEG
            key = (round(theta_deg * 100 / step) * step, self._lighting.sun_dir)  # as _shadow_heading_key
            if key != self._shadow_key:
                self._upload_shadow(shadow.triangles(*key))
                self._shadow_key = key
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_camlight(self.model, d)

    def _upload_shadow(self, tris: np.ndarray) -> None:
        """Write the triangles into the shadow mesh not drawn last, then draw that one.

        Rewriting the buffer the previous frame still reads would make the GL driver wait for
        that frame; alternating two meshes keeps frames pipelined.
        """
        back = 1 - self._shadow_front
        m, mid = self.model, self._shadow_meshes[back]
        n = min(len(tris), SHADOW_MAX_TRIANGLES)
        if len(tris) > SHADOW_MAX_TRIANGLES:
            log.warning("shadow has %d triangles; drawing the first %d", len(tris), SHADOW_MAX_TRIANGLES)
        va = m.mesh_vertadr[mid]
        m.mesh_vert[va : va + 3 * n] = tris[:n].reshape(-1, 3)
        m.mesh_vert[va + 3 * n : va + 3 * self._shadow_used[back]] = 0.0  # the rest of the last shape
        self._shadow_used[back] = n
        self._make_current()
        mujoco.mjr_uploadMesh(m, self.renderer._mjr_context, mid)  # noqa: SLF001
        self._option.geomgroup[SHADOW_GROUPS[back]] = self._shadows_on
        self._option.geomgroup[SHADOW_GROUPS[self._shadow_front]] = False
        self._shadow_front = back

    def _make_current(self) -> None:
        """Uploads go to the current GL context: make it this sensor's (several sensors may live in a process)."""
        ctx = self.renderer._gl_context  # noqa: SLF001
        if ctx is not None:
            ctx.make_current()

    # -- rendering --------------------------------------------------------------------------
    def render(
        self, state: Iterable[float], cond: str | Condition, out: np.ndarray | None = None
    ) -> np.ndarray:
        """The camera image (H, W, 3) uint8 at ``state = (px, py, theta_deg)`` under ``cond``."""
        ((px, py, th),) = as_states(state)
        self.set_condition(cond)
        return self._render_one(px, py, th, out)

    def _render_one(self, px: float, py: float, theta_deg: float, out: np.ndarray | None) -> np.ndarray:
        """Pose, draw, read back, finish (lamps, haze) and noise one image (the condition is already set)."""
        self._place(px, py, theta_deg)
        self.renderer.update_scene(self.data, camera=self._cam, scene_option=self._option)
        img = self.renderer.render(out=out)
        self._finish(img)
        return self._noise.apply(img, self._noise.pick((px, py, theta_deg), self._cond_vector))

    def _finish(self, img: np.ndarray) -> None:
        """The image-space part of the camera, in place: the lamps' pool, the bulbs' glow and the haze."""
        self.finish.apply(img)

    def render_batch(
        self, states: Iterable[Iterable[float]] | np.ndarray, cond: str | Condition
    ) -> np.ndarray:
        """Images (N, H, W, 3) uint8 of every state under one condition.

        States are visited in order of heading, so consecutive renders share the shadow mesh
        (it depends on the heading only); each image is the one ``render`` gives for its state.
        """
        arr = as_states(states)
        w, h = self.scene.camera.resolution
        out = np.empty((len(arr), h, w, 3), np.uint8)
        self.set_condition(cond)
        for i in np.argsort(_shadow_heading_key(arr[:, 2]), kind="stable"):
            px, py, th = arr[i]
            self._render_one(float(px), float(py), float(th), out[i])
        return out

    @property
    def resolution(self) -> tuple[int, int]:
        return self.scene.camera.resolution

    def close(self) -> None:
        self.renderer.close()

    def __enter__(self) -> Sensor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
