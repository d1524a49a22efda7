"""The references an NRT is judged against, each computed from the same policy samples.

``exact`` is the exact BRT of the sampled policy along its characteristics (``flow_brt``: its
error is policy sampling's alone), ``grid_solver`` a semi-Lagrangian dynamic programme on a
regular grid (``grid_brt``), and ``nearest_condition`` the answer at a condition never sampled
from the exact references of the sampled ones (the nearest, or a blend of the two nearest).
"""

from reachability.references.exact import FlowBRT, flow_brt
from reachability.references.grid_solver import GridBRT, grid_brt
from reachability.references.nearest_condition import NearestCondition

__all__ = ["FlowBRT", "GridBRT", "NearestCondition", "flow_brt", "grid_brt"]
