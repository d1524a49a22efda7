"""MJCF names of the runway scene, in one place (bodies, geoms, materials, textures, lights, cameras)."""

AIRCRAFT_BODY = "aircraft"
WING_CAMERA = "wing_camera"
SUN = "sun"
AIRFIELD_GEOM = "airfield"
GRASS_GEOM = "grass"
SHADOW_BODY = "aircraft_shadow_body"
SHADOW_MESH = "aircraft_shadow"  # the shadow material
SHADOW_MESHES = ("aircraft_shadow_a", "aircraft_shadow_b")  # geoms and meshes, double-buffered
SKY_TEXTURE = "sky"
AIRFIELD_TEXTURE = "airfield"
GRASS_TEXTURE = "grass"
RUNWAY_LIGHTS = "runway_lights"
LIGHT_HALOS = "light_halos"
SKY_GEOM = "sky"
AIRCRAFT_PART_PREFIX = "aircraft_"
