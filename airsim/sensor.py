"""The sensor S(x, d): offscreen MuJoCo rendering of the wing camera for a state and a condition.

One ``Sensor`` holds one compiled scene and one reused ``mujoco.Renderer``. A condition
is applied by writing model fields (light, fog, material emission) and re-uploading the
small sky texture, never by recompiling; the aircraft and its shadow are mocap bodies.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable

import mujoco
import numpy as np

from airsim import gl, names, shadow
from airsim.camera import CameraConfig
from airsim.environment import Condition, Lighting, condition, lighting
from airsim.errors import InputError
from airsim.runway_specs import RunwaySpec, runway
from airsim.scene import NIGHT_GROUP, SHADOW_GROUPS, SHADOW_MAX_TRIANGLES, Scene, build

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


class Sensor:
    """Renders the wing camera of an aircraft on ``runway``: ``render(state, condition) -> (H, W, 3) uint8``."""

    def __init__(
        self,
        runway_name: str | RunwaySpec = "KMWH",
        resolution: tuple[int, int] | None = None,
        camera: CameraConfig | None = None,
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

    # -- conditions -------------------------------------------------------------------------
    def set_condition(self, cond: str | Condition) -> None:
        """Apply a condition's light, sky, haze and runway lights (no recompilation)."""
        c = condition(cond)
        if c == self._condition:
            return
        L = lighting(c)
        m = self.model
        m.light_dir[self._sun] = L.sun_dir
        m.light_diffuse[self._sun] = L.sun_diffuse
        m.light_ambient[self._sun] = L.ambient
        m.light_specular[self._sun] = (L.specular,) * 3
        self._write_sky(L)
        self._make_current()
        mujoco.mjr_uploadTexture(m, self.renderer._mjr_context, self._sky)  # noqa: SLF001 (the Renderer owns it)
        if self._lamp >= 0:
            m.mat_emission[self._lamp] = 0.15 + 0.85 * L.night
        m.mat_rgba[self._shadow_mat, 3] = L.shadow_alpha
        self._option.geomgroup[NIGHT_GROUP] = L.night > 0.01
        self._shadows_on = L.shadow_alpha > 0.005
        for i, g in enumerate(SHADOW_GROUPS):
            self._option.geomgroup[g] = self._shadows_on and i == self._shadow_front
        self._condition, self._lighting = c, L

    def _write_sky(self, L: Lighting) -> None:
        """Fill the sky texture: the horizon (haze) colour up to the horizon, then toward the zenith colour."""
        rows = self.model.tex_height[self._sky]
        elev = (np.arange(rows) + 0.5) / rows * 100.0 - 10.0  # row r holds elevation sky_row^-1(r)
        t = np.clip(elev / 60.0, 0.0, 1.0) ** 0.6
        top, hor = np.asarray(L.sky_top, np.float32), np.asarray(L.sky_horizon, np.float32)
        col = hor + t[:, None] * (top - hor)  # (rows, 3)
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
        va, vn = m.mesh_vertadr[mid], m.mesh_vertnum[mid]
        verts = np.zeros((vn, 3), np.float32)
        verts[: 3 * n] = tris[:n].reshape(-1, 3)
        m.mesh_vert[va : va + vn] = verts
        fa = m.mesh_faceadr[mid]
        m.mesh_face[fa : fa + SHADOW_MAX_TRIANGLES] = np.arange(3 * SHADOW_MAX_TRIANGLES).reshape(-1, 3)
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
        """Pose, draw, read back and haze one image (the condition is already set)."""
        self._place(px, py, theta_deg)
        self.renderer.update_scene(self.data, camera=self._cam, scene_option=self._option)
        img = self.renderer.render(out=out)
        return self._haze(img)

    def _haze(self, img: np.ndarray) -> np.ndarray:
        """Aerial perspective on the flat ground: blend each row toward the haze colour by its ground distance.

        Exact for a camera at fixed height and pitch over flat ground, which is what this sensor is;
        MuJoCo's own fog is not used because it blackens the skybox.
        """
        assert self._lighting is not None
        L = self._lighting
        key = (L.fog_start_m, L.fog_end_m)
        if key != self._haze_key:
            dist = self._row_ground_distance()
            f = np.clip((dist - L.fog_start_m) / (L.fog_end_m - L.fog_start_m), 0.0, 1.0) ** 0.8  # (H,)
            f[~np.isfinite(dist)] = 0.0  # sky rows: the skybox has its own horizon haze
            rows = np.nonzero(f * 255 >= 1)[0]
            self._haze_rows = slice(int(rows.min()), int(rows.max()) + 1) if len(rows) else slice(0, 0)
            self._haze_weight = f[self._haze_rows, None, None].astype(np.float32)  # (R, 1, 1)
            self._haze_key = key
        band = img[self._haze_rows]
        if band.size:
            color = np.asarray(L.fog_rgb, np.float32) * 255.0
            band[:] = (band + self._haze_weight * (color - band) + 0.5).astype(np.uint8)
        return img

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
