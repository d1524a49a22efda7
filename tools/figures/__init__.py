"""Static PNG figures for reports (matplotlib, no display): tubes, trajectories, the detector."""

from tools.figures.detector import gallery_png, label_maps_png, qhat_alpha_png, roc_png
from tools.figures.trajectories import fig4_png, top_view_png
from tools.figures.tubes import overlay_png, overlays_png, slices_png

__all__ = [
    "fig4_png",
    "gallery_png",
    "label_maps_png",
    "overlay_png",
    "overlays_png",
    "qhat_alpha_png",
    "roc_png",
    "slices_png",
    "top_view_png",
]
