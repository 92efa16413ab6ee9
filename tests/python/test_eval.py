"""`phasor eval` against metrics computed independently with numpy, on files numpy writes; and
numpy reading the PFM files `phasor synth` writes."""

import json
import subprocess

import numpy as np
import pytest
from conftest import RELEASE, read_pfm


def numpy_metrics(pred, gt):
    valid = np.isfinite(gt)
    e = np.abs(pred[valid].astype(np.float64) - gt[valid])
    e[~np.isfinite(e)] = np.inf
    out = {"pixels": int(valid.sum()), "epe": e.mean(), "rms": np.sqrt((e**2).mean())}
    for t in [0.5, 1.0, 2.0, 3.0, 4.0]:
        out[f"bad{t}"] = 100 * (e > t).mean()
    out["d1"] = 100 * ((e > 3) & (e > 0.05 * np.abs(gt[valid]))).mean()
    return out


@pytest.mark.parametrize("seed", [0, 1])
def test_metrics_match_numpy(tmp_path, seed):
    rng = np.random.default_rng(seed)
    gt = rng.uniform(1, 120, (37, 53)).astype(np.float32)
    gt[rng.random(gt.shape) < 0.1] = np.nan  # unknown truth
    pred = gt + rng.normal(0, 3, gt.shape).astype(np.float32)
    np.save(tmp_path / "pred.npy", pred)
    np.save(tmp_path / "gt.npy", gt.astype(np.float64))
    out = subprocess.run(
        [
            str(RELEASE / "phasor"),
            "eval",
            "--pred",
            str(tmp_path / "pred.npy"),
            "--gt",
            str(tmp_path / "gt.npy"),
            "--json",
        ],
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    got = json.loads(out)
    want = numpy_metrics(pred, gt)
    assert got["pixels"] == want["pixels"]
    # float64 accumulation on both sides: agreement to 1e-9 relative
    for k in ["epe", "rms", "d1"]:
        assert got[k] == pytest.approx(want[k], rel=1e-9), k
    for t in ["0.5", "1", "2", "3", "4"]:
        assert got["bad"][t] == pytest.approx(want[f"bad{float(t)}"], rel=1e-9), t


def test_synth_pfm_reads_in_numpy(tmp_path):
    subprocess.run(
        [str(RELEASE / "phasor"), "synth", str(tmp_path), "--count", "1", "--size", "40x60", "--max-disp", "20"],
        check=True,
    )
    d = read_pfm(tmp_path / "scene_000" / "disp0GT.pfm")
    assert d.shape == (40, 60)
    assert np.isfinite(d).all() and (d > 0).all() and d.max() <= 20
