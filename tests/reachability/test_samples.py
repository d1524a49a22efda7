"""Policy samples: the grid, the values of the policy, validation with one-line errors, the storage round trip."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from airsim.taxinet import TrueStateController
from airsim.taxinet.controller import p_control
from reachability import PolicySamples, sample_state_policy
from reachability.samples import grid_axes
from tests.reachability.conftest import CONDITIONS, RUNWAY, SAMPLE_GRID, Biased


def _replace(s: PolicySamples, **kw: object) -> PolicySamples:
    fields = {f.name: getattr(s, f.name) for f in dataclasses.fields(s)}
    return PolicySamples(**{**fields, **kw})  # type: ignore[arg-type]


def test_grid_layout_and_values(samples: PolicySamples) -> None:
    nx, ny, nt = SAMPLE_GRID
    assert len(samples) == len(CONDITIONS) * nx * ny * nt
    assert samples.states.dtype == np.float32 and samples.u.dtype == np.float32
    px, py, th = grid_axes(samples.domain, SAMPLE_GRID)
    assert px[0] == -15.0 and px[-1] == 15.0 and py[0] == 100.0 and py[-1] == 300.0 and th[-1] == 30.0
    assert samples.domain.half_width_m == 10.0 and samples.domain.domain_half_width_m == 15.0
    grid = samples.states.reshape(len(CONDITIONS), nx, ny, nt, 3)
    np.testing.assert_allclose(grid[1, :, 0, 0, 0], px, atol=1e-5)  # C order: px, py, theta
    np.testing.assert_allclose(grid[0, 3, 2, :, 2], th, atol=1e-5)
    # u is the P-controller of the true state, estimates are (px, theta), conditions their parameter vectors
    want = p_control(samples.states[:, [0, 2]].astype(np.float64))
    np.testing.assert_allclose(samples.u, want, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(samples.estimates, samples.states[:, [0, 2]])
    assert samples.condition_names == CONDITIONS
    np.testing.assert_allclose(samples.condition[-1], [22.5, 0.9], rtol=1e-6)
    assert samples.grid_u().shape == (2, nx, ny, nt)


def test_policy_without_estimates_gives_nan() -> None:
    s = sample_state_policy(Biased(2.0), RUNWAY, ["morning-clear"], grid=(5, 2, 5))
    assert np.isnan(s.estimates).all() and np.isfinite(s.u).all()


def test_save_load_round_trip(samples: PolicySamples, tmp_path: Path) -> None:
    samples.save(tmp_path / "s")
    back = PolicySamples.load(tmp_path / "s")
    for name in ("states", "condition", "condition_index", "estimates", "u"):
        np.testing.assert_array_equal(getattr(back, name), getattr(samples, name))
    assert back.domain == samples.domain and back.grid_shape == samples.grid_shape
    assert back.content_hash() == samples.content_hash()
    assert back.config["policy"] == "TrueStateController"


def test_load_rejects_a_corrupt_copy(samples: PolicySamples, tmp_path: Path) -> None:
    d = samples.save(tmp_path / "s")
    with np.load(d / "samples.npz") as z:
        arrays = {k: z[k] for k in z.files}
    arrays["u"] = arrays["u"] + 1.0
    np.savez_compressed(d / "samples.npz", **arrays)
    with pytest.raises(ValueError, match="sha256"):
        PolicySamples.load(d)


def test_constructible_from_arrays() -> None:
    """Scattered samples, as a vision sampler would write them: plain arrays and a domain."""
    rng = np.random.default_rng(0)
    s0 = sample_state_policy(TrueStateController(), RUNWAY, ["evening-clear"], grid=(3, 2, 3))
    x = rng.uniform(s0.domain.lower, s0.domain.upper, (50, 3))
    s = PolicySamples(
        states=x,
        condition=np.tile([18.1, 0.0], (50, 1)),
        condition_names=["evening-clear"],
        condition_index=np.zeros(50, int),
        estimates=np.full((50, 2), np.nan),
        u=np.zeros(50),
        domain=s0.domain,
    )
    assert s.grid_shape is None and len(s) == 50


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"u": "nan"}, "`u` must be finite"),
        ({"states": "nan"}, "`states` must be finite"),
        (
            {"condition_names": ["morning-clear", "noon-foggy"]},
            "unknown condition 'noon-foggy'; valid conditions",
        ),
        ({"u": "short"}, r"`u` must have shape \(22326,\)"),
        ({"condition_index": "big"}, "`condition_index` must index the 2 condition names"),
        ({"states": "outside"}, r"`states` must lie in the domain .* has px = 16"),
        ({"grid_shape": (61, 3, 60)}, "`grid_shape` .* must hold"),
    ],
)
def test_bad_samples_give_one_line_errors(
    samples: PolicySamples, change: dict[str, object], message: str
) -> None:
    kw: dict[str, object] = {}
    for name, how in change.items():
        if how == "nan":
            arr = getattr(samples, name).copy()
            arr.reshape(len(arr), -1)[3, 0] = np.nan
            kw[name] = arr
        elif how == "short":
            kw[name] = getattr(samples, name)[:-1]
        elif how == "big":
            arr = samples.condition_index.copy()
            arr[0] = 5
            kw[name] = arr
        elif how == "outside":
            arr = samples.states.copy()
            arr[0, 0] = 16.0
            kw[name] = arr
        else:
            kw[name] = how
    with pytest.raises(ValueError, match=message) as err:
        _replace(samples, **kw)
    assert "\n" not in str(err.value)


def test_vision_policy_cannot_be_sampled_without_images() -> None:
    class NeedsImages(Biased):
        needs_images = True

    with pytest.raises(ValueError, match="must be a state policy"):
        sample_state_policy(NeedsImages(0.0), RUNWAY, ["morning-clear"], grid=(3, 2, 3))
