"""How the world is seen: the wing camera's config, the MuJoCo scene, the sensor S(x, d), the image finishing.

Nothing here is imported with the package: ``airsim`` chooses the GL backend before any module of it loads mujoco.
"""
