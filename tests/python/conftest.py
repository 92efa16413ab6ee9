"""Fixtures: the Rust-built test graphs and the plugin library, from the release build; and the
tests' own reader of the PFM files the tools write."""

import importlib.util
import os
import pathlib
import subprocess

import numpy as np
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
RELEASE = pathlib.Path(os.environ.get("PHASOR_RELEASE_DIR", ROOT / "target" / "release"))
PLUGIN = RELEASE / "libphasornet_ops.so"
TOOLS = ROOT / "graphs" / "phasornet" / "python" / "tools"


def tool(name):
    """A script of graphs/phasornet/python/tools as a module: the folder is no package."""
    spec = importlib.util.spec_from_file_location(name, TOOLS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="session")
def zoo(tmp_path_factory):
    out = tmp_path_factory.mktemp("zoo")
    exe = RELEASE / "phasor-test-graphs"
    assert exe.exists(), f"{exe} is missing: run scripts/test.sh, which builds it"
    subprocess.run([str(exe), str(out)], check=True)
    return out


@pytest.fixture(scope="session")
def plugin():
    assert PLUGIN.exists(), f"{PLUGIN} is missing: run scripts/test.sh, which builds it"
    return str(PLUGIN)


def session(path, plugin=None):
    import onnxruntime as ort

    opts = ort.SessionOptions()
    if plugin:
        opts.register_custom_ops_library(plugin)
    return ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])


def record(suite, case, returncode, seconds, ok):
    """Appends one hostile case's outcome to $PHASOR_CAMPAIGN_LOG (JSON lines), when it is set:
    the campaign's counts in docs/deploy.md come from this log."""
    log = os.environ.get("PHASOR_CAMPAIGN_LOG")
    if log:
        import json

        with open(log, "a") as f:
            f.write(
                json.dumps(
                    {"suite": suite, "case": case, "returncode": returncode, "seconds": round(seconds, 3), "output": ok}
                )
                + "\n"
            )


def read_pfm(path):
    """A one-channel PFM as [H, W], top row first, written here from the format's definition
    (not the package's reader, which some tests check)."""
    with open(path, "rb") as f:
        assert f.readline().strip() == b"Pf"
        w, h = map(int, f.readline().split())
        scale = float(f.readline())
        data = np.frombuffer(f.read(), dtype="<f4" if scale < 0 else ">f4")
    return np.flipud(data.reshape(h, w))
