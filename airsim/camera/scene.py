"""MJCF scene assembly with MjSpec: airfield, grass, runway lights, sky, sun and the aircraft.

``build(spec, camera)`` returns a compiled model in which a condition changes only model
fields (light colours, material emission, fog, sky texture data), so switching conditions
never recompiles. The aircraft is a mocap body carrying the wing camera.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
import trimesh

from airsim.camera import aircraft, names
from airsim.camera import elements as scene_elements
from airsim.camera.config import CameraConfig
from airsim.camera.imaging import Imaging, encode_texture
from airsim.world import runway_lights
from airsim.world.painter import LATERAL_HALF_M, grass_tile, map_frame, paint_runway
from airsim.world.runways import RunwaySpec

SHADOW_MAX_TRIANGLES = 256  # the union of the hulls needs 110-160 triangles
NIGHT_GROUP = 3  # geoms drawn only at night (light halos): hidden by day, so they cost nothing
EXTENT_M = 100.0  # model extent: znear/zfar and fog distances are fractions of it
GRASS_HALF_M = 2900.0
GRASS_TILE_M = 25.0
SKY_RADIUS_M = 2800.0  # inside zfar; the grass beyond it is hidden by the dome's skirt
SKY_ROWS = 64
SHADOW_GROUPS = (4, 5)  # two shadow meshes, drawn in turn: one is rewritten while the other is in use
PLANE_GRID_M = 200.0  # MuJoCo draws a plane as a grid of this spacing; 0 = its default


@dataclass(frozen=True)
class Scene:
    """A compiled runway scene and the spec it came from."""

    model: mujoco.MjModel
    runway: RunwaySpec
    camera: CameraConfig
    without: frozenset[str] = frozenset()  # the scene elements left out (airsim.camera.elements)


def _boxes(centers: np.ndarray, half_sizes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One mesh of axis-aligned boxes with ``half_sizes`` (N, 3) at ``centers`` (N, 3)."""
    unit = trimesh.creation.box(extents=(2.0, 2.0, 2.0))
    v0, f0 = np.asarray(unit.vertices), np.asarray(unit.faces)
    n = len(centers)
    verts = (v0[None] * half_sizes[:, None] + centers[:, None]).reshape(-1, 3)  # (N*8, 3)
    faces = (f0[None] + (np.arange(n) * len(v0))[:, None, None]).reshape(-1, 3)
    return verts, faces


def _glows(centers: np.ndarray, radii: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One mesh of octahedra (8 faces each): the glowing bulbs of the runway lights at night."""
    v0 = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], np.float64)
    f0 = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]])
    n = len(centers)
    verts = (v0[None] * radii[:, None, None] + centers[:, None]).reshape(-1, 3)
    faces = (f0[None] + (np.arange(n) * len(v0))[:, None, None]).reshape(-1, 3)
    return verts, faces


def _grass_quads(x0: float, x1: float, y0: float, y1: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Four ground quads around the rectangle [x0, x1] x [y0, y1], out to GRASS_HALF_M, with tiled UVs."""
    G = GRASS_HALF_M
    verts: list[tuple[float, float, float]] = []
    faces: list[tuple[int, int, int]] = []
    uv: list[tuple[float, float]] = []
    for cx0, cx1, cy0, cy1 in ((-G, x0, -G, G), (x1, G, -G, G), (x0, x1, -G, y0), (x0, x1, y1, G)):
        k = len(verts)
        corners = [(cx0, cy0), (cx1, cy0), (cx1, cy1), (cx0, cy1)]
        verts += [(x, y, -0.01) for x, y in corners]
        uv += [(x / GRASS_TILE_M, y / GRASS_TILE_M) for x, y in corners]
        faces += [(k, k + 1, k + 2), (k, k + 2, k + 3)]
    return np.array(verts), np.array(faces), np.array(uv)


def _sky_dome(radius: float = SKY_RADIUS_M, n_az: int = 24) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A dome seen from inside, elevation -10..90 deg, with v = the elevation's row in the sky texture."""
    elevs = np.radians(np.array([-10.0, -1.0, 0.0, 1.5, 4.0, 8.0, 15.0, 25.0, 40.0, 60.0, 80.0]))
    az = np.linspace(0, 2 * np.pi, n_az + 1)
    verts, uv = [], []
    for e in elevs:
        for a in az:
            verts.append((radius * np.cos(e) * np.sin(a), radius * np.cos(e) * np.cos(a), radius * np.sin(e)))
            uv.append((a / (2 * np.pi), sky_row(np.degrees(e))))
    faces = []
    w = n_az + 1
    for i in range(len(elevs) - 1):
        for j in range(n_az):
            a, b, c, d = i * w + j, i * w + j + 1, (i + 1) * w + j + 1, (i + 1) * w + j
            faces += [(a, b, c), (a, c, d)]  # wound to face inward
    return np.array(verts), np.array(faces), np.array(uv)


def sky_row(elevation_deg: float | np.ndarray) -> float | np.ndarray:
    """Texture coordinate v of an elevation on the sky dome (0 at -10 deg, 1 at 90 deg)."""
    return (np.asarray(elevation_deg) + 10.0) / 100.0


def _add_mesh_geom(
    spec: mujoco.MjSpec,
    body: mujoco.MjsBody,
    name: str,
    verts: np.ndarray,
    faces: np.ndarray,
    material: str,
    uv: np.ndarray | None = None,
    group: int = 0,
) -> None:
    mesh = spec.add_mesh(name=name)
    mesh.uservert = np.asarray(verts, np.float64).ravel().tolist()
    mesh.userface = np.asarray(faces, np.int32).ravel().tolist()
    if uv is not None:
        mesh.usertexcoord = np.asarray(uv, np.float64).ravel().tolist()
    mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL
    body.add_geom(
        name=name,
        type=mujoco.mjtGeom.mjGEOM_MESH,
        meshname=name,
        material=material,
        contype=0,
        conaffinity=0,
        mass=1e-3,
        group=group,
    )


def _texture_2d(spec: mujoco.MjSpec, name: str, img: np.ndarray) -> None:
    h, w = img.shape[:2]
    tex = spec.add_texture(name=name, type=mujoco.mjtTexture.mjTEXTURE_2D, width=w, height=h, nchannel=3)
    tex.data = np.ascontiguousarray(img).tobytes()


def _material(
    spec: mujoco.MjSpec,
    name: str,
    rgba: tuple[float, ...] = (1, 1, 1, 1),
    texture: str | None = None,
    texrepeat: tuple[float, float] = (1, 1),
    specular: float = 0.1,
    shininess: float = 0.1,
    texuniform: bool = False,
    emission: float = 0.0,
) -> None:
    mat = spec.add_material(
        name=name, rgba=list(rgba), specular=specular, shininess=shininess, reflectance=0.0, emission=emission
    )
    if texture:
        mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = texture
        mat.texrepeat = list(texrepeat)
        mat.texuniform = texuniform  # True: texrepeat counts repetitions per metre


def _configure_visual(spec: mujoco.MjSpec, camera: CameraConfig) -> None:
    """Set the offscreen buffer, quality and clip planes: cheap software rendering at the camera's size."""
    w, h = camera.resolution
    vis = spec.visual
    vis.global_.offwidth, vis.global_.offheight = w, h
    vis.quality.offsamples = 0  # no MSAA: llvmpipe pays 2-3x for it; textures are mipmapped
    vis.quality.shadowsize = 0  # the aircraft's shadow is projected geometry, not a shadow map
    vis.map.znear, vis.map.zfar = 0.002, 45.0  # x extent: 0.2 m .. 4.5 km
    spec.stat.extent = EXTENT_M
    spec.stat.center = [0.0, 200.0, 0.0]


def _encode_rgba(imaging: Imaging, rgba: tuple[float, ...]) -> tuple[float, ...]:
    """A material colour re-encoded for the camera's tone curve (the alpha stays)."""
    g = imaging.tone_gamma
    return (*(float(c) ** (1 / g) for c in rgba[:3]), *rgba[3:])


def _add_ground(spec: mujoco.MjSpec, runway: RunwaySpec, imaging: Imaging, without: frozenset[str]) -> None:
    """Add the painted airfield plane and the tiled grass around it (one mesh of four quads, none under it)."""
    frame = map_frame(runway)
    img = paint_runway(runway, without=without)
    _texture_2d(spec, names.AIRFIELD_TEXTURE, encode_texture(imaging, img))
    _texture_2d(spec, names.GRASS_TEXTURE, encode_texture(imaging, grass_tile(runway)))
    _material(spec, names.AIRFIELD_TEXTURE, texture=names.AIRFIELD_TEXTURE, specular=0.15, shininess=0.05)
    _material(spec, names.GRASS_TEXTURE, texture=names.GRASS_TEXTURE, specular=0.02)
    wb = spec.worldbody
    wb.add_geom(
        name=names.AIRFIELD_GEOM,
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[LATERAL_HALF_M, (frame.y1 - frame.y0) / 2, PLANE_GRID_M],
        pos=[0, (frame.y1 + frame.y0) / 2, 0.0],
        material=names.AIRFIELD_TEXTURE,
        contype=0,
        conaffinity=0,
    )
    gv, gf, guv = _grass_quads(frame.x0, frame.x1, frame.y0, frame.y1)
    _add_mesh_geom(spec, wb, names.GRASS_GEOM, gv, gf, names.GRASS_TEXTURE, uv=guv)


def _add_sky(spec: mujoco.MjSpec) -> mujoco.MjsBody:
    """Add the sky dome on a mocap body that follows the aircraft; returns that body (it carries the shadow too).

    The dome is textured with a vertical gradient rewritten per condition.
    """
    spec.add_texture(
        name=names.SKY_TEXTURE, type=mujoco.mjtTexture.mjTEXTURE_2D, width=2, height=SKY_ROWS, nchannel=3
    ).data = bytes(2 * SKY_ROWS * 3)
    _material(
        spec, names.SKY_TEXTURE, texture=names.SKY_TEXTURE, specular=0.0, shininess=0.0, emission=1.0
    )  # unlit: the texture is the colour
    shadow_body = spec.worldbody.add_body(
        name=names.SHADOW_BODY, mocap=True
    )  # follows the aircraft's position, not its yaw
    sv, sf, suv = _sky_dome()
    _add_mesh_geom(spec, shadow_body, names.SKY_GEOM, sv, sf, names.SKY_TEXTURE, uv=suv)
    return shadow_body


def _add_runway_lights(
    spec: mujoco.MjSpec, runway: RunwaySpec, imaging: Imaging, without: frozenset[str]
) -> None:
    """Add the lights (airsim.world.runway_lights): per element and colour, one mesh of fixtures, one of night bulbs.

    White fixtures share the material the sensor brightens at night; coloured ones glow by their bulbs.
    """
    white = _encode_rgba(imaging, (*runway.lights.edge_color, 1.0))
    _material(spec, names.RUNWAY_LIGHTS, rgba=white, specular=0.3)
    _material(spec, names.LIGHT_HALOS, rgba=white, specular=0.0, shininess=0.0, emission=1.0)
    wb = spec.worldbody
    for ls in runway_lights.light_sets(runway, without):
        n = len(ls.positions)
        size = np.tile([0.12, 0.12, 0.18] if ls.elevated else [0.18, 0.18, 0.02], (n, 1))
        radius = np.full(n, 0.3 if ls.elevated else 0.22)
        color = _encode_rgba(imaging, (*ls.colour, 1.0))
        fixture, bulb = light_geom_names(ls.element, ls.colour_name)
        if ls.colour_name == "white":
            fixture_mat = names.RUNWAY_LIGHTS
        else:
            fixture_mat = fixture
            _material(spec, fixture_mat, rgba=color, specular=0.3, emission=0.15)
        _material(spec, bulb, rgba=color, specular=0.0, shininess=0.0, emission=1.0)
        on_ground = np.column_stack([ls.positions, size[:, 2]])  # boxes stand on the ground
        tops = np.column_stack([ls.positions, 2 * size[:, 2] + 0.05])
        _add_mesh_geom(spec, wb, fixture, *_boxes(on_ground, size), fixture_mat)
        _add_mesh_geom(spec, wb, bulb, *_glows(tops, radius), bulb, group=NIGHT_GROUP)


def light_geom_names(element: str, colour: str) -> tuple[str, str]:
    """The geoms (and materials) of one light set: its fixtures and its night bulbs."""
    return f"{names.RUNWAY_LIGHTS}_{element}_{colour}", f"{names.LIGHT_HALOS}_{element}_{colour}"


def element_geoms(model: mujoco.MjModel) -> dict[str, list[int]]:
    """Geom ids of each lit element in a built model (for segmentation renders; painted ones are the airfield's)."""
    out: dict[str, list[int]] = {}
    for gid in range(model.ngeom):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, gid) or ""
        for element in scene_elements.LIT:
            if name.startswith((f"{names.RUNWAY_LIGHTS}_{element}_", f"{names.LIGHT_HALOS}_{element}_")):
                out.setdefault(element, []).append(gid)
    return out


def _add_shadow_meshes(spec: mujoco.MjSpec, shadow_body: mujoco.MjsBody) -> None:
    """Add the aircraft's shadow: flat placeholder meshes on ``shadow_body``, rewritten per render (airsim.camera.shadow)."""
    _material(spec, names.SHADOW_MESH, rgba=(0, 0, 0, 0.5), specular=0.0, shininess=0.0)
    k = np.arange(SHADOW_MAX_TRIANGLES)
    base = np.stack([k % 16, k // 16, np.zeros_like(k)], 1).astype(
        np.float64
    )  # distinct placeholder triangles
    tri = np.array([[0, 0, 0], [0.5, 0, 0], [0, 0.5, 0]])
    sverts = (base[:, None] + tri[None]).reshape(-1, 3)
    sfaces = np.arange(3 * SHADOW_MAX_TRIANGLES).reshape(-1, 3)
    for name, group in zip(names.SHADOW_MESHES, SHADOW_GROUPS, strict=True):
        _add_mesh_geom(spec, shadow_body, name, sverts, sfaces, names.SHADOW_MESH, group=group)


def _add_aircraft(spec: mujoco.MjSpec, camera: CameraConfig) -> None:
    """Add the aircraft as a mocap body of coloured parts, carrying the wing camera."""
    body = spec.worldbody.add_body(name=names.AIRCRAFT_BODY, mocap=True)
    for part in aircraft.parts():
        mat = names.AIRCRAFT_PART_PREFIX + part.name
        _material(spec, mat, rgba=_encode_rgba(camera.imaging, part.rgba), specular=0.4, shininess=0.5)
        _add_mesh_geom(spec, body, mat, part.vertices, part.faces, mat)
    body.add_camera(
        name=names.WING_CAMERA,
        pos=[camera.right_m, camera.forward_m, camera.height_m],
        xyaxes=camera.xyaxes(),
        fovy=camera.fovy_deg,
    )


def build(
    runway: RunwaySpec, camera: CameraConfig | None = None, *, without: frozenset[str] = frozenset()
) -> Scene:
    """Assemble and compile the scene of ``runway`` seen by ``camera``, less the scene elements ``without``.

    ``without`` (airsim.camera.elements) is for counterfactual renders: painted elements are left out of
    the ground texture, lit ones out of the model; camera elements are the sensor's, and ignored here.
    """
    camera = camera or CameraConfig()
    without = scene_elements.elements(without)
    spec = mujoco.MjSpec()
    spec.modelname = f"runway_{runway.name}"
    _configure_visual(spec, camera)
    # the order of the additions fixes the element ids, so it is kept
    _add_ground(spec, runway, camera.imaging, without & set(scene_elements.PAINTED))
    shadow_body = _add_sky(spec)
    _add_runway_lights(spec, runway, camera.imaging, without)
    _add_shadow_meshes(spec, shadow_body)

    # --- the sun (directional; shadows are projected, not mapped)
    sun = spec.worldbody.add_light(name=names.SUN, pos=[0, 0, 200], dir=[0, 0, -1], castshadow=False)
    sun.type = mujoco.mjtLightType.mjLIGHT_DIRECTIONAL

    _add_aircraft(spec, camera)
    model = spec.compile()
    for name in names.SHADOW_MESHES:
        _prepare_shadow(model, name)
    return Scene(model=model, runway=runway, camera=camera, without=without)


def _prepare_shadow(model: mujoco.MjModel, name: str) -> None:
    """Put a shadow geom's frame at its body's origin so vertices can be written relative to the aircraft."""
    gid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)
    mid = model.geom_dataid[gid]
    assert model.mesh_vertnum[mid] == 3 * SHADOW_MAX_TRIANGLES, "the compiler merged shadow vertices"
    model.geom_pos[gid] = 0.0
    model.geom_quat[gid] = (1.0, 0.0, 0.0, 0.0)
    model.geom_sameframe[gid] = 0  # not the body's inertial frame any more: use geom_pos/geom_quat
    model.mesh_pos[mid] = 0.0  # the compiler moved the placeholder to its inertial frame: undo it
    model.mesh_quat[mid] = (1.0, 0.0, 0.0, 0.0)
    model.geom_rbound[gid] = 1e4
    na, nn = model.mesh_normaladr[mid], model.mesh_normalnum[mid]
    model.mesh_normal[na : na + nn] = (0.0, 0.0, 1.0)
