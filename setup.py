"""The package list: the four packages, the top-level ``assets/`` folder shipped inside ``airsim`` as
``airsim.assets`` (the runway specs ``airsim.infra.paths`` reads through ``importlib.resources``), and the
top-level ``studies/`` shipped as ``tools.studies`` (the study files ``tools.study_files`` finds by name)."""

from setuptools import find_packages, setup

setup(
    packages=[
        *find_packages(include=["airsim*", "reachability*", "safety*", "tools*"]),
        "airsim.assets",
        "airsim.assets.runways",
        "tools.studies",
    ],
    package_dir={"airsim.assets": "assets", "tools.studies": "studies"},
)
