"""The package list: the four packages, and the top-level ``assets/`` folder shipped inside ``airsim`` as
``airsim.assets`` (the runway specs ``airsim.paths`` reads through ``importlib.resources``)."""

from setuptools import find_packages, setup

setup(
    packages=[
        *find_packages(include=["airsim*", "reachability*", "safety*", "tools*"]),
        "airsim.assets",
        "airsim.assets.runways",
    ],
    package_dir={"airsim.assets": "assets"},
)
