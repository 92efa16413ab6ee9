"""The shipped checkpoints (graphs/phasornet/weights/): phasor-export's default model and its
`--variant lite` model each score what their label says on the first held-out scenes, and see
depth.

The label records `phasor eval` (onnxruntime) on the first 8 scenes of its held-out set. Another
sitting gives the same numbers up to float32 summation order inside onnxruntime's kernels,
about 1e-6 px per pixel: EPE may move by far less than 0.005 px, and D1 by the few pixels whose
error sits within that of the 3 px threshold, far below 0.02 percentage points (26 of 1,048,576
pixels). A wrong weight, tap or padding moves both by much more.
"""

import json
import subprocess

import onnx
import pytest
from conftest import RELEASE, ROOT
from phasornet import Config
from safetensors import safe_open

WEIGHTS = ROOT / "graphs" / "phasornet" / "weights"
# each checkpoint, and the phasor-export arguments whose architecture it was trained for
CHECKPOINTS = {"phasornet-real-v6": [], "phasornet-lite-real-v2": ["--variant", "lite"]}
EPE_TOLERANCE = 0.005
D1_TOLERANCE = 0.02


def run(args):
    return subprocess.run([str(a) for a in args], capture_output=True, text=True)


@pytest.fixture(scope="module", params=sorted(CHECKPOINTS))
def scored(request, tmp_path_factory):
    name = request.param
    label = json.loads((WEIGHTS / f"{name}.json").read_text())
    assert label["name"] == name
    subset = label["heldout"]["first_8"]
    d = tmp_path_factory.mktemp("shipped")
    o = run([RELEASE / "phasor", "synth", d / "scenes", *subset["synth"].split()])
    assert o.returncode == 0, o.stderr
    o = run([RELEASE / "phasor-export", d / "model.onnx", *CHECKPOINTS[name]])
    assert o.returncode == 0, o.stderr
    assert "warning" not in o.stderr, o.stderr
    assert o.returncode == 0, o.stderr
    o = run(
        [
            RELEASE / "phasor",
            "eval",
            "--model",
            d / "model.onnx",
            "--dataset",
            "middlebury",
            "--root",
            d / "scenes",
            "--json",
            d / "eval.json",
            "--threads",
            "2",
        ]
    )
    assert o.returncode == 0, o.stderr
    return label, subset, json.loads((d / "eval.json").read_text())


def test_scores_its_documented_figures(scored):
    label, subset, result = scored
    total = result["total"]
    assert len(result["images"]) == 8
    assert abs(total["epe"] - subset["epe"]) <= EPE_TOLERANCE, (total["epe"], subset["epe"])
    assert abs(total["d1"] - subset["d1"]) <= D1_TOLERANCE, (total["d1"], subset["d1"])


def test_is_labelled_with_how_it_was_trained(scored):
    label, _, _ = scored
    assert "procedural" in label["summary"] and "not trained on any real dataset" in label["summary"]
    assert label["dtype"] == "float16"
    stages = label["stages"]
    assert stages[0]["trained_by"] == "phasor-train"
    for stage in stages:
        assert stage["trained_by"] in ("phasor-train", "average_weights")
        if stage["trained_by"] == "average_weights":  # an average of checkpoints of its own lineage
            assert len(stage["members"]) >= 2 and stage["steps"] == 0
            assert abs(sum(m["weight"] for m in stage["members"]) - 1) < 1e-9
            assert "then averaged" in label["summary"]
    assert f"{sum(s['steps'] for s in stages)} steps" in label["summary"]
    size = (WEIGHTS / f"{label['name']}.safetensors").stat().st_size
    assert size <= 25_000_000


def test_sees_depth(scored):
    # a flat map scores the spread of the ground truth; on these scenes predicting each scene's
    # mean disparity gives an EPE of several pixels, which the model must beat by far
    _, subset, result = scored
    assert result["total"]["epe"] < 0.5 * subset["flat_epe"], (result["total"]["epe"], subset["flat_epe"])


def test_the_default_file_records_its_architecture(tmp_path):
    # phasor-export --weights with the shipped file alone exports the architecture of its label,
    # every field given, the d_init window included
    name = next(n for n, args in CHECKPOINTS.items() if not args)
    label = json.loads((WEIGHTS / f"{name}.json").read_text())
    with safe_open(WEIGHTS / f"{name}.safetensors", "np") as f:
        recorded = json.loads(f.metadata()["phasornet.config"])
    assert recorded == Config.from_dict(label["config"]).to_dict() == label["config"]
    assert recorded["d_init_window"] == Config.variant("default").d_init_window > 0
    o = run([RELEASE / "phasor-export", tmp_path / "m.onnx", "--weights", WEIGHTS / f"{name}.safetensors"])
    assert o.returncode == 0 and "warning" not in o.stderr and "note" not in o.stderr, o.stderr
    meta = {p.key: p.value for p in onnx.load(tmp_path / "m.onnx", load_external_data=False).metadata_props}
    assert json.loads(meta["phasornet.config"]) == recorded
