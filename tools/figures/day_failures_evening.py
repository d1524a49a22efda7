"""Why the TaxiNet default errs more at evening than a constant: its 8x16 input per condition, measured.

Reads a rendered dataset (the quickstart's ``render/dataset``: KMWH, 1,500 uniform states a
condition) and a controller, and per condition measures the 8x16 image before and after the
mean-0.5 shift (brightness, contrast, clipped share), the CTE error by true CTE, and three
test-time counterfactuals on the evening (the network unchanged): each image's contrast scaled to
the training conditions' mean, and the frames re-rendered without the aircraft's shadow or the
sky's gradient. ``python -m tools.figures.day_failures_evening [--out DIR]`` writes
``evening.json`` and ``evening.png``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

TRAINING = ("morning-clear", "morning-overcast", "night-clear")  # the default's training conditions
EVENING = "evening-clear"
PX_BINS = np.linspace(-15.0, 15.0, 7)  # true CTE bins [m] of the error-by-CTE panel
RERENDER_N = 300  # evening states re-rendered per counterfactual scene
SEED = 0
SKY_ROWS = (
    3  # rows of the 8x16 image above the horizon in our camera (the evening-minus-morning map's bright band)
)


def blocks(images: np.ndarray) -> np.ndarray:
    """The 8x16 block values before the shift (N, 128): mean of each block's 16 brightest pixels, in [0, 1]."""
    from airsim.taxinet.preprocess import TINY_SIZE, brightest_block_means, crop_gray

    return brightest_block_means(crop_gray(images, TINY_SIZE)).reshape(len(images), -1)


def shifted(raw: np.ndarray) -> np.ndarray:
    """The network's input (N, 128) from raw blocks: mean 0.5, clipped to [0, 1] (``preprocess.tiny_features``)."""
    return np.clip(raw - raw.mean(axis=1, keepdims=True) + 0.5, 0.0, 1.0).astype(np.float32)


def contrast_matched(feats: np.ndarray, target_std: float) -> np.ndarray:
    """Each input's deviation from its mean scaled to ``target_std``, re-clipped (N, 128)."""
    mean = feats.mean(axis=1, keepdims=True)
    std = feats.std(axis=1, keepdims=True) + 1e-6
    return np.clip(mean + (feats - mean) * (target_std / std), 0.0, 1.0).astype(np.float32)


def predict(ctrl: Any, feats: np.ndarray) -> np.ndarray:
    """The network's (CTE [m], HE [deg]) (N, 2) of inputs (N, 128), bypassing the image preprocessing."""
    import torch

    from airsim.taxinet.preprocess import TAXINET_SHAPE

    with torch.inference_mode():
        x = torch.from_numpy(feats.reshape(-1, 1, *TAXINET_SHAPE))
        return ctrl.model(x).double().numpy()  # type: ignore[no-any-return]


def _rmse(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean((a - b) ** 2)))


def by_condition(dataset: str | Path, ctrl: Any) -> dict[str, dict[str, np.ndarray]]:
    """Per condition: states (N, 3), raw block means (N, 128), inputs (N, 128) and CTE predictions (N,)."""
    from airsim.datasets.reader import Dataset

    ds = Dataset(dataset)
    out: dict[str, dict[str, np.ndarray]] = {}
    for ci, cond in enumerate(ds.conditions):
        parts: dict[str, list[np.ndarray]] = {"state": [], "raw": []}
        for b in ds.batches(500, rows=np.flatnonzero(ds.condition_index == ci)):
            parts["state"].append(b.state)
            parts["raw"].append(blocks(b.images))
        got = {k: np.concatenate(v) for k, v in parts.items()}
        got["feats"] = shifted(got["raw"])
        got["cte"] = predict(ctrl, got["feats"])[:, 0]
        out[cond] = got
    return out


def rerendered(ctrl: Any, states: np.ndarray, without: str) -> tuple[float, float]:
    """Evening CTE RMSE at ``states`` rendered with the default scene, then without one element (same exposure)."""
    from airsim.camera.sensor import Sensor

    with Sensor("KMWH") as base, Sensor("KMWH", without={without}) as variant:
        base.set_condition(EVENING)
        variant.share_exposure(base)
        a = ctrl.estimate(base.render_batch(states, EVENING))[:, 0]
        b = ctrl.estimate(variant.render_batch(states, EVENING))[:, 0]
    return _rmse(a, states[:, 0]), _rmse(b, states[:, 0])


def measure(
    dataset: str | Path, model: str | Path
) -> tuple[dict[str, Any], dict[str, dict[str, np.ndarray]]]:
    """The numbers of the finding (JSON-able) and the per-condition arrays the figure draws."""
    from airsim.taxinet import load

    ctrl = load(str(model))
    data = by_condition(dataset, ctrl)
    stds = {c: float(data[c]["feats"].std(axis=1).mean()) for c in TRAINING if c in data}
    all_px = np.concatenate([d["state"][:, 0] for d in data.values()])
    doc: dict[str, Any] = {"constant_predictor_cte_m": float(all_px.std()), "conditions": {}}
    for cond, d in data.items():
        px, raw, feats = d["state"][:, 0], d["raw"], d["feats"]
        bins = np.digitize(px, PX_BINS[1:-1])
        doc["conditions"][cond] = {
            "raw_brightness_mean": float(raw.mean()),
            "raw_brightness_p5_p95": [float(v) for v in np.percentile(raw.mean(axis=1), [5, 95])],
            "input_contrast_std": float(feats.std(axis=1).mean()),
            "clipped_share_at_1": float((feats >= 1.0).mean()),
            "clipped_share_at_0": float((feats <= 0.0).mean()),
            "cte_rmse_m": _rmse(d["cte"], px),
            "cte_pred_std_m": float(d["cte"].std()),
            "cte_slope": float(np.polyfit(px, d["cte"], 1)[0]),
            "cte_corr": float(np.corrcoef(px, d["cte"])[0, 1]),
            "cte_rmse_by_px_bin_m": [
                _rmse(d["cte"][bins == k], px[bins == k]) for k in range(len(PX_BINS) - 1)
            ],
            "cte_rmse_contrast_matched_m": {
                t: _rmse(predict(ctrl, contrast_matched(feats, stds[t]))[:, 0], px) for t in stds
            },
        }
    doc["training_input_contrast_std"] = stds
    doc["px_bins_m"] = PX_BINS.tolist()
    ev = data[EVENING]["state"]
    pick = np.random.default_rng(SEED).choice(len(ev), size=min(RERENDER_N, len(ev)), replace=False)
    for element in ("shadow", "sky"):
        with_it, without = rerendered(ctrl, ev[pick], element)
        doc[f"evening_rerendered_{RERENDER_N}"] = doc.get(
            f"evening_rerendered_{RERENDER_N}", {"default": with_it}
        )
        doc[f"evening_rerendered_{RERENDER_N}"][f"without_{element}"] = without
    doc["same_states_morning_vs_evening"], data["_diff"] = same_states(ctrl, ev[pick])
    return doc, data


def same_states(ctrl: Any, states: np.ndarray) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """The same states rendered by morning and by evening: each one's CTE RMSE, and where their inputs differ (8x16)."""
    from airsim.camera.sensor import Sensor
    from airsim.taxinet.preprocess import TAXINET_SHAPE

    with Sensor("KMWH") as sensor:
        raw_m = blocks(sensor.render_batch(states, "morning-clear"))
        raw_e = blocks(sensor.render_batch(states, EVENING))
    morning, evening = shifted(raw_m), shifted(raw_e)
    diff = (evening - morning).mean(axis=0).reshape(TAXINET_SHAPE)  # (8, 16) evening minus morning
    top = SKY_ROWS * TAXINET_SHAPE[1]  # the first SKY_ROWS rows of the flattened 8x16 image

    def rmse(feats: np.ndarray) -> float:
        return _rmse(predict(ctrl, feats)[:, 0], states[:, 0])

    doc = {
        "n": len(states),
        "cte_rmse_morning_m": rmse(morning),
        "cte_rmse_evening_m": rmse(evening),
        "input_mean_abs_diff": float(np.abs(evening - morning).mean()),
        "diff_map_8x16": np.round(diff, 4).tolist(),
        "sky_rows": SKY_ROWS,
        "cte_rmse_evening_with_morning_sky_rows_m": rmse(
            shifted(np.concatenate([raw_m[:, :top], raw_e[:, top:]], 1))
        ),
        "cte_rmse_morning_with_evening_sky_rows_m": rmse(
            shifted(np.concatenate([raw_e[:, :top], raw_m[:, top:]], 1))
        ),
        "cte_rmse_evening_minus_mean_diff_m": rmse(
            np.clip(evening - diff.reshape(1, -1), 0, 1).astype(np.float32)
        ),
    }
    return doc, {"diff": diff}


def evening_png(doc: dict[str, Any], data: dict[str, dict[str, np.ndarray]], out: str | Path) -> Path:
    """Four panels: raw brightness, input contrast, predicted vs true CTE, CTE error by true CTE; per condition."""
    from tools.figures.common import _plt, _save

    plt = _plt()
    fig, ax = plt.subplots(1, 5, figsize=(18, 3.4))
    colours = {
        "morning-clear": "#e69f00",
        "morning-overcast": "#999999",
        "evening-clear": "#d55e00",
        "night-clear": "#0072b2",
    }
    centres = 0.5 * (PX_BINS[1:] + PX_BINS[:-1])
    for cond, d in data.items():
        if cond.startswith("_"):
            continue
        c, m = colours.get(cond, "k"), doc["conditions"][cond]
        ax[0].hist(d["raw"].mean(axis=1), bins=40, range=(0, 1), histtype="step", color=c, label=cond)
        ax[1].hist(d["feats"].std(axis=1), bins=40, range=(0, 0.4), histtype="step", color=c, label=cond)
        ax[2].scatter(
            d["state"][:, 0], d["cte"], s=2, color=c, alpha=0.35, label=f"{cond} ({m['cte_rmse_m']:.2f} m)"
        )
        ax[3].plot(centres, m["cte_rmse_by_px_bin_m"], "o-", color=c, label=cond)
    ax[0].set(
        title="8x16 block values before the shift\n(per-image mean)",
        xlabel="brightness [0, 1]",
        ylabel="images",
    )
    ax[1].set(title="network input contrast\n(per-image std after the shift)", xlabel="std")
    ax[2].plot([-15, 15], [-15, 15], "k--", lw=0.8)
    ax[2].set(title="predicted vs true CTE", xlabel="true CTE [m]", ylabel="predicted CTE [m]")
    ax[3].axhline(doc["constant_predictor_cte_m"], color="k", ls=":", label="constant predictor")
    ax[3].set(title="CTE RMSE by true CTE", xlabel="true CTE [m]", ylabel="RMSE [m]")
    for a in ax[:4]:
        a.legend(fontsize=6)
    im = ax[4].imshow(data["_diff"]["diff"], cmap="RdBu_r", vmin=-0.2, vmax=0.2)
    ax[4].set(
        title="evening minus morning input, same states\n(mean over states, 8x16)", xticks=[], yticks=[]
    )
    fig.colorbar(im, ax=ax[4], fraction=0.03)
    fig.suptitle("TaxiNet default (quickstart, KMWH): its 8x16 input and CTE error per condition", fontsize=9)
    fig.tight_layout()
    return _save(fig, out)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m tools.figures.day_failures_evening", description=__doc__)
    parser.add_argument("--dataset", default="runs/quickstart/render/dataset")
    parser.add_argument("--controller", default="runs/quickstart/controller/model")
    parser.add_argument("--out", default="runs/bench/day_failures")
    args = parser.parse_args(argv)
    doc, data = measure(args.dataset, args.controller)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "evening.json").write_text(json.dumps(doc, indent=1))
    print(json.dumps(doc, indent=1))
    print(evening_png(doc, data, out / "evening.png"))


if __name__ == "__main__":
    main()
