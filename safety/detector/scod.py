"""SCOD (Sharma, Azizan, Pavone 2021): out-of-distribution scores from a sketch of the network's Fisher.

For a network ``f(x; w)`` with normalised outputs ``z`` (d = 2) under a unit-variance Gaussian
likelihood, the Fisher (= Gauss-Newton) of the fit inputs is ``F = sum_i J_i^T J_i`` with
``J_i = dz(x_i)/dw`` (d x P). A Laplace posterior with an isotropic prior of precision ``eps``
has covariance ``(F + eps I)^-1``; with ``F ~ U diag(lam) U^T`` (top ``k`` eigenpairs),

    (F + eps I)^-1 ~ (1/eps) (I - U diag(lam / (lam + eps)) U^T),

so the posterior predictive variance of a new input, summed over the outputs, is the score::

    var(x) = tr(J (F + eps I)^-1 J^T)
           = (1/eps) (||J(x)||_F^2 - sum_j lam_j / (lam_j + eps) ||J(x) u_j||^2).

Directions the training data pin down (``lam_j >> eps``) contribute nothing; an input whose
gradient leaves that subspace gets up to the prior's ``||J||_F^2 / eps``. The SCOD reference
code reports ``sqrt(eps var(x))`` (its ``eps`` is our ``1 / eps``): the same ranking.

``F`` (P x P) is never formed. A randomized Nystrom sketch (Tropp et al. 2017) needs only
``Y = F Q = sum_i J_i^T (J_i Q)`` for an orthonormal Gaussian test matrix ``Q`` (P x s,
``s = k + oversample``), one pass over the data with per-sample Jacobians from
``torch.func`` (``vmap(jacrev)`` of a ``functional_call``); ``power_iters`` extra passes
(``Q <- orth(F Q)``) sharpen it when the spectrum decays slowly (default 1: on a small MLP
it takes the top eigenvalues' relative error from ~1e-2 to ~1e-7; on TaxiCNN one pass over
1,000 inputs costs ~2.5 s on one core).
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.func import functional_call, jacrev, vmap

from airsim.infra import model_files
from airsim.infra.errors import InputError
from airsim.taxinet.controller import VisionController
from airsim.taxinet.networks import TaxiNetwork, architecture

SCHEMA = "safety-scod/1"


class _Normalised(nn.Module):
    """A TaxiNetwork as the map to its normalised output ``z`` (input standardisation included)."""

    def __init__(self, net: TaxiNetwork) -> None:
        super().__init__()
        self.inner = net

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.inner.normalised(x)


def _body(model: nn.Module | VisionController) -> nn.Module:
    """The module whose output is the normalised ``z``: a TaxiNetwork's ``normalised``, or ``model`` itself."""
    net = model.model if isinstance(model, VisionController) else model
    if not isinstance(net, nn.Module):
        raise TypeError(f"`model` must be a torch module or VisionController; got {type(model).__name__}.")
    return _Normalised(net) if isinstance(net, TaxiNetwork) else net


class SCOD:
    """SCOD on a network: ``fit(inputs)`` sketches the Fisher, ``score(inputs) -> (N,)`` is the predictive variance.

    ``k`` eigenpairs are kept from a sketch of ``k + oversample`` columns (fewer where ``F`` has
    lower rank); ``eps`` is the prior precision; ``power_iters`` extra passes over the data
    sharpen the sketch; ``seed`` draws the test matrix. Inputs are network inputs (features) as numpy
    arrays or tensors; ``score_images`` takes camera images for a TaxiNetwork.
    """

    def __init__(
        self,
        model: nn.Module | VisionController,
        k: int = 20,
        oversample: int = 10,
        eps: float = 1.0,
        power_iters: int = 1,
        seed: int = 0,
    ) -> None:
        if k < 1:
            raise InputError(f"`k` must be >= 1; got {k}.")
        if oversample < 0:
            raise InputError(f"`oversample` must be >= 0; got {oversample}.")
        if not eps > 0:
            raise InputError(f"`eps` (prior precision) must be > 0; got {eps}.")
        if power_iters < 0:
            raise InputError(f"`power_iters` must be >= 0; got {power_iters}.")
        net = model.model if isinstance(model, VisionController) else model
        self.arch = net.arch if isinstance(net, TaxiNetwork) else None
        self.net = _body(model).eval()
        self.params = {n: p.detach() for n, p in self.net.named_parameters() if p.requires_grad}
        self.buffers = {n: b.detach() for n, b in self.net.named_buffers()}
        self.n_params = sum(p.numel() for p in self.params.values())
        if k > self.n_params:
            raise InputError(f"`k` must be <= the network's {self.n_params} parameters; got {k}.")
        self.k, self.oversample, self.eps, self.power_iters, self.seed = k, oversample, eps, power_iters, seed
        self.eigenvalues: torch.Tensor | None = None  # (k,) float64, descending
        self.eigenvectors: torch.Tensor | None = None  # (P, k) float64, orthonormal columns
        self.input_shape: tuple[int, ...] | None = None
        self.info: dict[str, Any] = {}
        self._jac = vmap(jacrev(self._single), in_dims=(None, 0))

    def _single(self, params: dict[str, torch.Tensor], x: torch.Tensor) -> torch.Tensor:
        return functional_call(self.net, (params, self.buffers), (x.unsqueeze(0),)).squeeze(0)  # (d,)

    def _inputs(self, inputs: np.ndarray | torch.Tensor, fitting: bool = False) -> torch.Tensor:
        x = torch.as_tensor(np.asarray(inputs) if not isinstance(inputs, torch.Tensor) else inputs)
        dtype = next(iter(self.params.values())).dtype
        if x.ndim < 2 or len(x) < 1:
            raise InputError(
                f"`inputs` must be a batch (N >= 1, ...) of network inputs; got shape {tuple(x.shape)}."
            )
        if not fitting and self.input_shape is not None and tuple(x.shape[1:]) != self.input_shape:
            raise InputError(
                f"`inputs` must have the fit inputs' shape (N, {', '.join(map(str, self.input_shape))}); "
                f"got shape {tuple(x.shape)}."
            )
        return x.to(dtype)

    def jacobians(self, x: torch.Tensor) -> torch.Tensor:
        """Per-sample Jacobians ``dz/dw`` (B, d, P) float64 of a batch of network inputs (B, ...)."""
        jac = self._jac(self.params, x)  # name -> (B, d, *param_shape)
        return torch.cat([j.reshape(len(x), j.shape[1], -1) for j in jac.values()], dim=2).double()

    def _batches(self, x: torch.Tensor, batch_size: int) -> list[torch.Tensor]:
        return [x[i : i + batch_size] for i in range(0, len(x), batch_size)]

    def _fisher_times(self, x: torch.Tensor, q: torch.Tensor, batch_size: int) -> torch.Tensor:
        """``F q = sum_i J_i^T (J_i q)`` (P, s), one pass over the inputs."""
        y = torch.zeros_like(q)  # (P, s)
        for xb in self._batches(x, batch_size):
            g = self.jacobians(xb).reshape(-1, self.n_params)  # (B d, P)
            y += g.T @ (g @ q)  # (P, s)
        return y

    @torch.no_grad()
    def fit(self, inputs: np.ndarray | torch.Tensor, batch_size: int = 64) -> SCOD:
        """Sketch the top-``k`` eigenpairs of the Fisher over ``inputs`` (N, ...) network inputs; returns self."""
        if batch_size < 1:
            raise InputError(f"`batch_size` must be >= 1; got {batch_size}.")
        t0 = time.perf_counter()
        x = self._inputs(inputs, fitting=True)  # (N, ...)
        s = min(self.k + self.oversample, self.n_params)
        gen = torch.Generator().manual_seed(self.seed)
        q, _ = torch.linalg.qr(torch.randn(self.n_params, s, generator=gen, dtype=torch.float64))  # (P, s)
        for _ in range(self.power_iters):
            q, _ = torch.linalg.qr(self._fisher_times(x, q, batch_size))
        y = self._fisher_times(x, q, batch_size)  # (P, s) = F q
        # Nystrom F ~ Y (Q^T Y)^-1 Y^T, stabilised by a shift nu (Tropp et al. 2017, Alg. 3)
        nu = float(np.sqrt(self.n_params) * np.finfo(np.float64).eps * torch.linalg.norm(y))
        y_nu = y + nu * q  # (P, s)
        w, v = torch.linalg.eigh((q.T @ y_nu + y_nu.T @ q) / 2)  # (s,), (s, s): Q^T Y_nu = V diag(w) V^T
        keep = w > w.max() * 1e-12  # F of rank < s leaves Q^T Y_nu singular: use its pseudo-inverse
        e = y_nu @ v[:, keep] / w[keep].sqrt()  # (P, r): E E^T = Y_nu (Q^T Y_nu)^+ Y_nu^T
        u, sig, _ = torch.linalg.svd(e, full_matrices=False)  # (P, r), (r,)
        lam = torch.clamp(sig**2 - nu, min=0.0)  # (r,) descending
        self.eigenvalues, self.eigenvectors = lam[: self.k].clone(), u[:, : self.k].clone()  # fewer if r < k
        self.input_shape = tuple(x.shape[1:])
        self.info = {"n_fit": len(x), "sketch_size": s, "fit_seconds": time.perf_counter() - t0}
        return self

    @torch.no_grad()
    def score(self, inputs: np.ndarray | torch.Tensor, batch_size: int = 64) -> np.ndarray:
        """Posterior predictive variance (N,) float64 of network inputs (N, ...): larger is less familiar."""
        if self.eigenvalues is None or self.eigenvectors is None:
            raise RuntimeError("SCOD must be fit before scoring; call fit(inputs) or SCOD.load first.")
        if batch_size < 1:
            raise InputError(f"`batch_size` must be >= 1; got {batch_size}.")
        x = self._inputs(inputs)
        shrink = self.eigenvalues / (self.eigenvalues + self.eps)  # (k,)
        out = []
        for xb in self._batches(x, batch_size):
            g = self.jacobians(xb)  # (B, d, P)
            total = (g**2).sum(dim=(1, 2))  # (B,) ||J||_F^2
            proj = ((g @ self.eigenvectors) ** 2).sum(dim=1)  # (B, k) ||J u_j||^2
            out.append(torch.clamp(total - proj @ shrink, min=0.0) / self.eps)  # (B,)
        return torch.cat(out).numpy()

    def features(self) -> Callable[[np.ndarray], np.ndarray]:
        """The feature function of the model's architecture: camera images (N, H, W, 3) uint8 -> inputs."""
        if self.arch is None:
            raise TypeError(
                "`score_images` needs a TaxiNetwork or VisionController; this model has no feature function."
            )
        return architecture(self.arch).features

    def score_images(self, images: np.ndarray, batch_size: int = 64) -> np.ndarray:
        """``score`` of camera images (N, H, W, 3) uint8, through the controller's feature function."""
        return self.score(self.features()(images), batch_size=batch_size)

    def params_sha256(self) -> str:
        """SHA-256 of the model's parameters: ties a saved sketch to the network it was fit on."""
        h = hashlib.sha256()
        for name, p in self.params.items():
            h.update(name.encode())
            h.update(p.detach().cpu().contiguous().numpy().tobytes())
        return h.hexdigest()

    def save(self, path: str | Path, *, overwrite: bool = False) -> Path:
        """Write the sketch as ``NAME.pt`` (a dict of tensors) beside ``NAME.json`` (its card); returns the ``.pt``.

        An existing sketch is replaced only with ``overwrite``, and a file that is not a saved sketch never.
        """
        if self.eigenvalues is None or self.eigenvectors is None or self.input_shape is None:
            raise RuntimeError("SCOD must be fit before saving; call fit(inputs) first.")
        card = {
            "schema": SCHEMA,
            "score": "(1/eps)(||J||_F^2 - sum_j lam_j/(lam_j+eps) ||J u_j||^2), J = dz/dw of normalised outputs",
            "k": self.k,
            "oversample": self.oversample,
            "eps": self.eps,
            "power_iters": self.power_iters,
            "seed": self.seed,
            "arch": self.arch,
            "n_params": self.n_params,
            "input_shape": list(self.input_shape),
            "params_sha256": self.params_sha256(),
            "eigenvalues": self.eigenvalues.tolist(),
            **self.info,
        }
        return model_files.write_pair(
            path,
            {"eigenvalues": self.eigenvalues, "eigenvectors": self.eigenvectors},
            card,
            overwrite=overwrite,
        )

    @classmethod
    def load(cls, path: str | Path, model: nn.Module | VisionController) -> SCOD:
        """The sketch saved at ``path`` (``NAME``, ``NAME.pt`` or ``NAME.json``), on the ``model`` it was fit on."""
        card, state = model_files.read_pair(path, SCHEMA, "SCOD sketch")
        _, card_path = model_files.pair_paths(path)
        scod = cls(
            model,
            k=card["k"],
            oversample=card["oversample"],
            eps=card["eps"],
            power_iters=card["power_iters"],
            seed=card["seed"],
        )
        if scod.params_sha256() != card["params_sha256"]:
            raise InputError(f"`model` must be the network {card_path} was fit on; its parameters differ.")
        scod.eigenvalues, scod.eigenvectors = state["eigenvalues"], state["eigenvectors"]
        scod.input_shape = tuple(card["input_shape"])
        scod.info = {k: card[k] for k in ("n_fit", "sketch_size", "fit_seconds") if k in card}
        return scod
