"""Multilinear interpolation of values on a regular (px, py, theta) grid per condition, in torch.

For a grid with nodes ``lo_j + i h_j`` (``h_j = (hi_j - lo_j) / (n_j - 1)``) and values
``G[c, i, j, k]``, the interpolant at a point ``x`` of condition ``c`` is::

    g(x) = sum over the 8 corners of the cell of x of  w_px w_py w_theta G[c, corner]

with the usual hat weights. Points outside the grid are clamped onto it (the nearest boundary
value). An axis with a single node is constant along it.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from airsim.infra.errors import InputError


class RegularGrid:
    """Node coordinates of a regular 3-d grid: ``lower (3,)``, ``upper (3,)``, ``shape (NX, NY, NT)``."""

    def __init__(
        self, lower: Sequence[float] | np.ndarray, upper: Sequence[float] | np.ndarray, shape: Sequence[int]
    ) -> None:
        if len(lower) != 3 or len(upper) != 3 or len(shape) != 3:
            raise InputError(f"`shape` must be three counts; got {tuple(shape)}.")
        if min(int(n) for n in shape) < 1:
            raise InputError(f"`shape` counts must all be >= 1; got {tuple(shape)}.")
        self.shape = tuple(int(n) for n in shape)
        self.lower = [float(x) for x in lower]
        self.upper = [float(x) for x in upper]
        for j, n in enumerate(self.shape):
            if n == 1:  # a single node sits at the middle of its range
                mid = (self.lower[j] + self.upper[j]) / 2
                self.lower[j] = self.upper[j] = mid
            elif not self.upper[j] > self.lower[j]:
                raise InputError(f"`upper` must exceed `lower` on axis {j}; got {upper[j]} <= {lower[j]}.")

    @property
    def spacing(self) -> list[float]:
        """Node spacing h per axis (0 for a single-node axis)."""
        return [
            (hi - lo) / (n - 1) if n > 1 else 0.0
            for lo, hi, n in zip(self.lower, self.upper, self.shape, strict=True)
        ]

    def axes(self, dtype: torch.dtype = torch.float64) -> list[torch.Tensor]:
        """Node coordinates per axis: (NX,), (NY,), (NT,)."""
        return [
            torch.linspace(lo, hi, n, dtype=dtype)
            for lo, hi, n in zip(self.lower, self.upper, self.shape, strict=True)
        ]

    def nodes(self, dtype: torch.dtype = torch.float64) -> torch.Tensor:
        """All nodes as points (NX, NY, NT, 3)."""
        mesh = torch.meshgrid(*self.axes(dtype), indexing="ij")  # 3 x (NX, NY, NT)
        return torch.stack(mesh, dim=-1)

    def stencil(self, points: torch.Tensor, cond: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Flat node indices (P, 8) into ``values.reshape(-1)`` and weights (P, 8) of points (..., 3), conditions (...).

        ``interpolate(values, points, cond) == (values.reshape(-1)[idx] * w).sum(-1)``; a solver
        that interpolates at fixed points many times computes the stencil once.
        """
        p = points.reshape(-1, 3).to(torch.float64)  # (P, 3)
        c = cond.reshape(-1).to(device=p.device, dtype=torch.long)  # (P,)
        if c.numel() == 1:
            c = c.expand(p.shape[0])
        if c.shape != (p.shape[0],):
            raise InputError(
                f"`cond` must have one condition per point ({p.shape[0]}); got {tuple(cond.shape)}."
            )
        n = torch.tensor(self.shape, dtype=p.dtype, device=p.device)  # (3,) nodes per axis
        lower = torch.tensor(self.lower, dtype=p.dtype, device=p.device)
        scale = torch.tensor(  # node units per metre (degree); 0 on a single-node axis
            [
                (k - 1) / (hi - lo) if k > 1 else 0.0
                for lo, hi, k in zip(self.lower, self.upper, self.shape, strict=True)
            ],
            dtype=p.dtype,
            device=p.device,
        )
        s = torch.minimum(((p - lower) * scale).clamp(min=0.0), n - 1)  # (P, 3) node units, on the grid
        i0 = torch.minimum(s.floor(), (n - 2).clamp(min=0))  # (P, 3) the cell's lower node
        frac = s - i0  # (P, 3) the upper node's weight per axis (0 on a single-node axis)
        nx, ny, nt = self.shape
        i0 = i0.to(torch.long)
        base = ((c * nx + i0[:, 0]) * ny + i0[:, 1]) * nt + i0[:, 2]  # (P,) flat index of the lower corner
        step = [ny * nt if nx > 1 else 0, nt if ny > 1 else 0, 1 if nt > 1 else 0]
        offsets = torch.tensor(  # the 8 corners, (x, y, theta) in {0, 1}^3 with theta fastest
            [dx * step[0] + dy * step[1] + dt * step[2] for dx in (0, 1) for dy in (0, 1) for dt in (0, 1)],
            dtype=torch.long,
            device=p.device,
        )
        hat = torch.stack([1 - frac, frac], dim=2)  # (P, 3, 2) lower and upper weight per axis
        w = hat[:, 0, :, None, None] * hat[:, 1, None, :, None] * hat[:, 2, None, None, :]
        return base[:, None] + offsets, w.reshape(-1, 8)  # (P, 8), (P, 8)

    def interpolate(self, values: torch.Tensor, points: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        """Multilinear interpolant of ``values`` (C, NX, NY, NT) at ``points`` (..., 3) of conditions ``cond`` (...).

        Returns (...) in the dtype of ``values``. Points outside the grid are clamped onto it.
        """
        if tuple(values.shape[1:]) != self.shape:
            raise InputError(f"`values` must have shape (C, {self.shape}); got {tuple(values.shape)}.")
        idx, w = self.stencil(points.to(values.device), cond)  # (P, 8), (P, 8)
        out = (values.reshape(-1)[idx] * w.to(values.dtype)).sum(dim=-1)  # (P,)
        return out.reshape(points.shape[:-1])
