"""On-disk image datasets: a config, resumable unit-by-unit rendering into zarr, and a reader."""

from airsim.datasets.config import DatasetConfig, StatesSpec
from airsim.datasets.reader import Dataset
from airsim.datasets.writer import RenderSummary, render_dataset

__all__ = ["Dataset", "DatasetConfig", "RenderSummary", "StatesSpec", "render_dataset"]
