"""The phasornet-ops wheel (custom_ops/python, scripts/build_wheel.sh) as an onnxruntime user
gets it: pip-installed into a fresh venv that holds only onnxruntime, numpy and the wheel, it
gives the path of its library, and its helper and examples/python/infer.py (on .npy images, as
there is no Pillow there) give `phasor infer`'s disparity."""

import sys

import numpy as np
import onnxruntime
import pytest
from conftest import PLUGIN, RELEASE, ROOT
from PIL import Image

# the example's tolerance against `phasor infer`, and its way of running a command
from test_deploy import TOLERANCE, run


@pytest.fixture(scope="module")
def venv(tmp_path_factory):
    d = tmp_path_factory.mktemp("wheel")
    o = run([ROOT / "scripts" / "build_wheel.sh", d / "dist"], cwd=ROOT)
    assert o.returncode == 0, o.stderr
    (wheel,) = (d / "dist").glob("phasornet_ops-0.1.0-py3-none-linux_*.whl")
    o = run([sys.executable, "-m", "venv", d / "venv"])
    assert o.returncode == 0, o.stderr
    python = d / "venv" / "bin" / "python"
    # the versions this venv has, so that pip takes them from its cache
    pins = [f"onnxruntime=={onnxruntime.__version__}", f"numpy=={np.__version__}"]
    o = run([python, "-m", "pip", "install", "--quiet", "--disable-pip-version-check", *pins, wheel])
    assert o.returncode == 0, o.stderr
    o = run([RELEASE / "phasor-export", d / "model.onnx"])
    assert o.returncode == 0, o.stderr
    o = run([RELEASE / "phasor", "synth", d / "pairs", "--count", "1", "--size", "67x131"])
    assert o.returncode == 0, o.stderr
    scene = d / "pairs" / "scene_000"
    for view in ("im0", "im1"):
        np.save(d / f"{view}.npy", np.asarray(Image.open(scene / f"{view}.png").convert("RGB")))
    o = run(
        [RELEASE / "phasor", "infer", "--model", d / "model.onnx", "--threads", "1"]
        + [scene / "im0.png", scene / "im1.png", "-o", d / "rust.npy"]
    )
    assert o.returncode == 0, o.stderr
    return d, python


def test_the_installed_package_names_its_library_and_nothing_else_came_with_it(venv):
    d, python = venv
    code = (
        "import sys, phasornet_ops; print(phasornet_ops.get_library_path()); "
        "print(sorted(m for m in ('PIL', 'torch', 'cv2', 'phasornet') if m in sys.modules))"
    )
    o = run([python, "-c", code], cwd=d)
    assert o.returncode == 0, o.stderr
    path, loaded = o.stdout.splitlines()
    assert path.startswith(str(d / "venv")) and path.endswith("site-packages/phasornet_ops/libphasornet_ops.so")
    assert open(path, "rb").read() == PLUGIN.read_bytes()
    assert loaded == "[]"
    o = run([python, "-m", "pip", "list", "--format", "freeze"])
    names = {line.split("==")[0].lower() for line in o.stdout.split()}
    assert {"phasornet-ops", "onnxruntime", "numpy"} <= names and not names & {"pillow", "torch"}, names


def test_the_helper_and_the_example_give_phasor_infers_disparity(venv):
    d, python = venv
    code = (
        "import numpy as np, phasornet_ops\n"
        "s = phasornet_ops.Stereo('model.onnx', threads=1)\n"
        "np.save('helper.npy', s.disparity(np.load('im0.npy'), np.load('im1.npy')))\n"
    )
    o = run([python, "-c", code], cwd=d)
    assert o.returncode == 0, o.stderr
    example = ROOT / "examples" / "python" / "infer.py"
    o = run(
        [python, example, "--model", "model.onnx", "--threads", "1", "im0.npy", "im1.npy", "-o", "example.npy"], cwd=d
    )
    assert o.returncode == 0, o.stderr
    rust = np.load(d / "rust.npy")
    assert rust.shape == (67, 131) and rust.std() > 0
    for name in ("helper", "example"):
        ours = np.load(d / f"{name}.npy")
        assert ours.shape == rust.shape and ours.dtype == np.float32, name
        assert np.abs(ours - rust).max() <= TOLERANCE * np.abs(rust).max(), name
    # an image in the example without Pillow: the way out, not a traceback
    o = run(
        [python, example, "--model", "model.onnx", "pairs/scene_000/im0.png", "pairs/scene_000/im1.png", "-o", "x.npy"],
        cwd=d,
    )
    assert o.returncode != 0 and "needs Pillow (pip install pillow)" in o.stderr and "Traceback" not in o.stderr, (
        o.stderr
    )


def test_the_helper_refuses_what_it_cannot_run_by_name(venv):
    d, python = venv
    cases = [
        ("phasornet_ops.Stereo('missing.onnx')", "FileNotFoundError: missing.onnx: no such model file"),
        (
            "phasornet_ops.Stereo('model.onnx').disparity(np.zeros((64, 96, 3)), np.zeros((64, 80, 3)))",
            "left is 96x64 but right is 80x64",
        ),
        (
            "phasornet_ops.Stereo('model.onnx').disparity(np.zeros((64, 96, 2)), np.zeros((64, 96, 2)))",
            "left: expected an H x W or H x W x 3 image",
        ),
        (
            "phasornet_ops.Stereo('model.onnx').disparity(np.full((64, 96), np.nan), np.zeros((64, 96)))",
            "left: holds values that are not finite",
        ),
    ]
    for call, message in cases:
        o = run([python, "-c", f"import numpy as np, phasornet_ops; {call}"], cwd=d)
        assert o.returncode != 0 and message in o.stderr, (call, o.stderr)
