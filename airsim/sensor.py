"""The sensor S(x, d): offscreen MuJoCo rendering of the wing camera for a state and a condition.

One ``Sensor`` holds one compiled scene and one reused ``mujoco.Renderer``. A condition
is applied by writing model fields (light, fog, material emission) and re-uploading the
small sky texture, never by recompiling; the aircraft and its shadow are mocap bodies.

What the camera adds (airsim.imaging, airsim.aircraft_lights): the exposure gain and the
tone curve are folded into the lights and textures; the aircraft's lamps light the flat
ground in image space (the camera and the lamps are rigid on the aircraft, so the pool's
irradiance at each pixel is one map per camera: the scene is drawn lit as at the pool's
brightest and each pixel darkened to its own irradiance, which keeps 8-bit precision
where the pool is); then haze and seeded noise.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable
from dataclasses import dataclass

import cv2
import mujoco
import numpy as np

from airsim import aircraft_lights, gl, imaging, names, shadow
from airsim.camera import CameraConfig
from airsim.environment import Condition, Lighting, condition, lighting
from airsim.errors import InputError
from airsim.runway_specs import RunwaySpec, runway
from airsim.scene import NIGHT_GROUP, SHADOW_GROUPS, SHADOW_MAX_TRIANGLES, Scene, build

log = logging.getLogger(__name__)


SHADOW_HEADING_STEP_CENTIDEG = (
    25  # the shadow's heading is rounded to 0.25 deg (6 cm at the tip of a 15 m shadow)
)
BULB_LEVEL = 245  # while lamps light the ground, only emissive bulbs reach this level in the drawn image
LIT_CAP = (
    0.96  # ... because the ground is drawn at most this bright then (white paint stays under BULB_LEVEL)
)


@dataclass(frozen=True)
class _Fused:
    """The image-space finish of a condition under auto exposure: rows, per-pixel maps (uint8)."""

    rows: slice  # the band that is multiplied (ground rows with lamps, else the haze rows)
    haze_rows: slice
    haze_in_band: slice  # the haze rows within the band
    mult: np.ndarray  # (R, W, 3): 255 * lamp darkening * (1 - haze weight)
    add: np.ndarray  # (Rh, W, 3): 255 * haze weight * haze colour
    cap: np.ndarray | None  # (Rh, W, 3): a glowing bulb seen through the haze; None without bulbs


def _glow(band: np.ndarray) -> np.ndarray:
    """255 on the channels of ``band`` (R, W, 3) that reach BULB_LEVEL (the bulbs), 0 elsewhere."""
    flat = band.reshape(band.shape[0], -1)  # one channel: a scalar compares every value
    return cv2.compare(flat, BULB_LEVEL, cv2.CMP_GE).reshape(band.shape)  # type: ignore[call-overload,no-any-return]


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


class Sensor:
    """Renders the wing camera of an aircraft on ``runway``: ``render(state, condition) -> (H, W, 3) uint8``.

    ``camera`` holds the pose, the image size, the exposure and noise, and the aircraft's lamps;
    ``seed`` seeds the noise (a dataset renders with its own seed, rollouts with 0).
    """

    def __init__(
        self,
        runway_name: str | RunwaySpec = "KMWH",
        resolution: tuple[int, int] | None = None,
        camera: CameraConfig | None = None,
        seed: int = 0,
    ) -> None:
        spec = runway_name if isinstance(runway_name, RunwaySpec) else runway(runway_name)
        camera = camera or CameraConfig()
        if resolution is not None:
            camera = camera.model_copy(update={"resolution": tuple(resolution)})
            CameraConfig.model_validate(camera.model_dump())
        self.scene: Scene = build(spec, camera)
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
        self._haze_key: tuple[float, float] | None = None
        self._haze_rows = slice(0, 0)
        self._haze_weight = np.zeros((0, 1, 1), np.float32)
        self._fog_color = np.zeros(3, np.float32)
        self._fused: _Fused | None = None
        cam = self.scene.camera
        self._ground_xy, self._sees_ground = aircraft_lights.ground_points(cam)
        self._lamp_maps = {
            "taxi": self._lamp_map(cam.lights.taxi_lamp),
            "landing": self._lamp_map(cam.lights.landing_lamp),
        }
        rows = np.nonzero(self._sees_ground.any(axis=1))[0]
        self._ground_rows = slice(int(rows.min()), h) if len(rows) else slice(h, h)
        self._pool: np.ndarray | None = None  # (R, W, 3) uint8 darkening of the ground rows, 255 = none
        self._bulbs = False
        # (pixel index, albedo) of the metered ground, measured at the first auto-exposed condition
        self._meter: tuple[np.ndarray, np.ndarray] | None = None
        self.gain = 1.0  # the exposure gain of the current condition
        self.lit_pool_fraction = 0.0  # of the ground pixels, those lit mostly by the lamps
        self.lamp_levels: dict[str, float] = {"taxi": 0.0, "landing": 0.0}
        self.seed = imaging.check_seed(seed)
        self._noise = imaging.NoiseBank(cam.resolution, self.seed)
        self._cond_vector = np.zeros(2, np.float32)

    def _lamp_map(self, lamp: aircraft_lights.Lamp) -> np.ndarray:
        """The lamp's irradiance at full brightness on the ground each pixel sees (H, W); 0 off the ground."""
        e = aircraft_lights.ground_irradiance(lamp, self._ground_xy)
        return np.where(self._sees_ground, e, 0.0).astype(np.float32)

    # -- conditions -------------------------------------------------------------------------
    def set_condition(self, cond: str | Condition) -> None:
        """Apply a condition's light, sky, haze, runway lights, lamps and exposure (no recompilation)."""
        c = condition(cond)
        if c == self._condition:
            return
        L = lighting(c)
        im = self.scene.camera.imaging
        m = self.model
        self.lamp_levels = self._lamp_levels(c, L)
        lamps = self._lamp_irradiance(self.lamp_levels)
        sin_e = max(0.0, -L.sun_dir[2])
        amb = np.asarray(L.ambient) * im.night_scale(L.night)  # linear light on the flat ground
        beam = np.asarray(L.sun_diffuse) * sin_e
        lit = float(np.mean(amb + beam))
        self.gain = self._metered_gain(lit, lamps)
        peak = float(lamps.max()) if lamps is not None else 0.0
        full, shade = self._camera_value(amb + beam + peak), self._camera_value(amb + peak)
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
        self._shadows_on = L.shadow_alpha > 0.005
        for i, grp in enumerate(SHADOW_GROUPS):
            self._option.geomgroup[grp] = self._shadows_on and i == self._shadow_front
        self._set_pool(lit, lamps, float(np.mean(full)))
        self._bulbs = self._pool is not None and L.night > 0.01
        self._set_haze(L)
        self._set_fused()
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

    def _lamp_irradiance(self, levels: dict[str, float]) -> np.ndarray | None:
        """The lamps' irradiance on the ground each pixel sees (H, W), or None when all are off."""
        on = [level * self._lamp_maps[name] for name, level in levels.items() if level > 0]
        return np.sum(on, axis=0) if on else None

    def _camera_value(self, linear: np.ndarray) -> np.ndarray:
        """What the camera makes of linear light at the current gain: tone-mapped (auto) or scaled (fixed)."""
        im = self.scene.camera.imaging
        if im.exposure == "auto":
            return imaging.tone(im, linear, self.gain)
        return self.gain * np.asarray(linear, np.float64)

    def _set_pool(self, lit: float, lamps: np.ndarray | None, drawn: float) -> None:
        """The per-pixel darkening from the drawn ground level to each pixel's own lamp-lit level, and the pool's size."""
        self._pool, self.lit_pool_fraction = None, 0.0
        if lamps is None:
            return
        own = self._camera_value(lit + lamps)
        dark = np.where(self._sees_ground, np.minimum(1.0, own / drawn), 1.0)[self._ground_rows]
        self._pool = np.repeat(np.rint(dark * 255)[..., None], 3, axis=2).astype(np.uint8)
        share = (lamps / (lit + lamps))[self._sees_ground]
        self.lit_pool_fraction = float(np.mean(share >= 0.5))  # ground pixels lit mostly by the lamps

    def _metered_gain(self, lit: float, lamps: np.ndarray | None) -> float:
        """The exposure gain for a condition: airsim.imaging.metered_gain over the metered ground."""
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
        dist = np.hypot(*(self._ground_xy - np.array([cam.right_m, cam.forward_m])).transpose(2, 0, 1))
        lo, hi = imaging.METER_RANGE_M
        mask = self._sees_ground & (dist >= lo) & (dist <= hi)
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
        if self._lighting.shadow_alpha > 0:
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
        f = self._fused
        if f is None:  # fixed exposure: the pool, then the haze exactly as before the camera model
            if self._pool is not None:
                self._light_pool(img)
            self._haze(img)
            return
        band, hazed = img[f.rows], img[f.haze_rows]
        if not band.size:  # a tiny image may see no ground far enough for haze, and no lamps
            return
        glow = _glow(band) if f.cap is not None else None
        cv2.multiply(band, f.mult, band, scale=1 / 255)  # pool and haze darkening, one multiply
        if hazed.size:
            cv2.add(hazed, f.add, hazed)  # the haze's own light
        if glow is not None and f.cap is not None:
            if hazed.size:
                far = glow[f.haze_in_band]
                cv2.min(far, f.cap, far)  # bulbs in the haze are hazed too
            cv2.max(band, glow, band)

    def _light_pool(self, img: np.ndarray) -> None:
        """Darken each ground pixel from the drawn brightness to its own lamp-lit one; bulbs keep their glow."""
        assert self._pool is not None
        band = img[self._ground_rows]
        glow = _glow(band) if self._bulbs else None
        cv2.multiply(band, self._pool, band, scale=1 / 255)
        if glow is not None:
            cv2.max(band, glow, band)

    def _haze(self, img: np.ndarray) -> np.ndarray:
        """Aerial perspective on the flat ground: blend each row toward the haze colour by its ground distance.

        Exact for a camera at fixed height and pitch over flat ground, which is what this sensor is;
        MuJoCo's own fog is not used because it blackens the skybox.
        """
        band = img[self._haze_rows]
        if band.size:
            color = self._fog_color * 255.0
            band[:] = (band + self._haze_weight * (color - band) + 0.5).astype(np.uint8)
        return img

    def _set_haze(self, L: Lighting) -> None:
        """The haze's rows, weights (by ground distance) and colour (as the camera sees it) for a condition."""
        key = (L.fog_start_m, L.fog_end_m)
        if key != self._haze_key:
            dist = self._row_ground_distance()
            f = np.clip((dist - L.fog_start_m) / (L.fog_end_m - L.fog_start_m), 0.0, 1.0) ** 0.8  # (H,)
            f[~np.isfinite(dist)] = 0.0  # sky rows: the skybox has its own horizon haze
            rows = np.nonzero(f * 255 >= 1)[0]
            self._haze_rows = slice(int(rows.min()), int(rows.max()) + 1) if len(rows) else slice(0, 0)
            self._haze_weight = f[self._haze_rows, None, None].astype(np.float32)  # (R, 1, 1)
            self._haze_key = key
        im = self.scene.camera.imaging
        fog = np.asarray(L.fog_rgb, np.float64)
        if im.exposure == "auto":
            fog = imaging.tone(im, fog * im.night_scale(L.night), self.gain)
        self._fog_color = fog.astype(np.float32)

    def _set_fused(self) -> None:
        """Auto exposure: pool and haze as one multiply and one add of per-pixel uint8 maps (cheaper than floats)."""
        self._fused = None
        if self.scene.camera.imaging.exposure != "auto":
            return
        w = self.resolution[0]
        h0, h1 = self._haze_rows.start, self._haze_rows.stop
        rows = self._ground_rows if self._pool is not None else self._haze_rows
        if rows.start > h0 and h1 > h0:
            rows = slice(h0, rows.stop)
        n = rows.stop - rows.start
        keep = np.ones((n, w, 3), np.float32)
        if self._pool is not None:
            p0 = self._ground_rows.start - rows.start
            keep[p0 : p0 + self._pool.shape[0]] = self._pool / 255.0
        hz = slice(h0 - rows.start, h1 - rows.start)
        weight = self._haze_weight  # (R, 1, 1)
        keep[hz] *= 1 - weight
        add = np.broadcast_to(weight * self._fog_color * 255.0, (h1 - h0, w, 3))
        cap = (1 - weight) * 255.0 + add  # a full-glow bulb, hazed
        self._fused = _Fused(
            rows=rows,
            haze_rows=self._haze_rows,
            haze_in_band=hz,
            mult=np.rint(keep * 255).astype(np.uint8),
            add=np.ascontiguousarray(np.rint(add).astype(np.uint8)),
            cap=np.ascontiguousarray(np.rint(cap).astype(np.uint8)) if self._bulbs else None,
        )

    def _row_ground_distance(self) -> np.ndarray:
        """Distance [m] from the camera to the ground seen at each image row (inf at and above the horizon)."""
        cam = self.scene.camera
        _, h = cam.resolution
        tan_half = math.tan(math.radians(cam.fovy_deg) / 2)
        rows = (np.arange(h) + 0.5 - h / 2) / (h / 2)  # -1 top .. +1 bottom
        below_deg = cam.pitch_down_deg + np.degrees(np.arctan(rows * tan_half))  # angle below the horizon
        with np.errstate(divide="ignore"):
            dist = np.where(
                below_deg > 0.05, cam.height_m / np.sin(np.radians(np.maximum(below_deg, 0.05))), np.inf
            )
        return dist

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
