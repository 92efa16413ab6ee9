"""The PyTorch twin (graphs/phasornet/python) against the export, on the same weights.

The twin's `state_dict()` is what `phasor-export --save-weights` writes, and on those weights the
twin and the export compute the same function: all four outputs and the 24 `--probes` tensors
(features per level and view, the cost volume, each scale's refined volume, both GCFRM streams),
in onnxruntime with the plugin, onnxruntime on the standard-op export, tract, and OpenVINO (the
standard-op export, symbolic shapes, float32 precision hint), at 1x3x64x128,
1x3x67x131 (padded inside to 96x160) and 2x3x64x128.

Weights: seeded, then sharpened so the disparity is a real function of the images (std >= 20 px
for the disparity, >= 5 px for every per-scale output; 23-48 px on the default model): the three
CVR output convs are scaled by 300, which turns the near-uniform softmax of seeded weights into a
peaked one, and GCFRM's input conv reads the volume divided by 300 again so Stream-2 sees its
usual range. A flat map would hide errors in the volumes. The half-refine variant's convex
upsampling mask (its last conv) is scaled by 300 too, so its softmax picks taps.

Tolerance, per tensor: the reference is the twin in float64. Any float32 evaluation of the same
maths differs from it by accumulated rounding, and the twin in float32 measures that for each
tensor on each input. A runner passes when its difference from float64 is at most 8 times the
float32 twin's (summation orders differ: im2col vs direct convs, pocketfft vs rustfft, fused vs
split projections, AVX2 vs AVX-512 blockings, and a sum of products can round a few times worse in
one order than another), plus 2^-20 of the tensor's scale for tensors whose float32 twin happens to
round almost exactly. That the bound covers another order is tested on every host: two more
float32 evaluations of the twin, one with 1-ulp noise on its inputs and weights and one in
channels-last memory (other conv algorithms, other orders), are held to it as runners are.
A planted bug (a padding side, a tap, a sign) moves a tensor by 1e-3 to 1e2 of its scale.

What reads the finest volume (`c2f.cvr1`: d_init, GCFRM, the disparity) is compared given the
runner's own volume: the float64 and float32 twins are fed it (a forward hook on `c2f.cvr1`), and
the runner's tensors there are held to the bound those two give. The volume itself is held to its
bound against float64 like every other tensor. Splitting there keeps the bound true where the
volume's soft-argmin is sensitive: d_init's window is centred on the volume's argmax, which jumps
where two hypotheses are within rounding of each other, and its softmax moves by up to
(max |error of the volume|) x sum_k p_k |k - d| where two hypotheses inside the window nearly tie.
Both are first-order effects of the volume's rounding that a tensor-wide 8x can miss at one pixel.
A runner's volume within its bound B has the float64 argmax wherever the float64 top two differ by
more than 2B; a flip at such an (unambiguous) position fails.
"""

import json
import subprocess

import numpy as np
import pytest
import torch
from conftest import RELEASE, session
from phasornet import OUTPUTS, VARIANTS, Config, PhasorNet
from safetensors.torch import load_file, save_file

SHARPEN = 300.0
CASES = [(1, 64, 128), (1, 67, 131), (2, 64, 128)]
PROBES_EXPECTED = 24


def sharpened(weights: dict) -> dict:
    w = dict(weights)
    for scale in "421":
        for leaf in ("weight", "bias"):
            w[f"c2f.cvr{scale}.2.{leaf}"] = weights[f"c2f.cvr{scale}.2.{leaf}"] * SHARPEN
    reads = weights["refine.input.weight"].clone()
    reads[:, :192] /= SHARPEN  # the columns that read the finest volume (D = 192)
    w["refine.input.weight"] = reads
    if "refine.upsample.1.weight" in weights:
        # seeded, the convex upsampling's softmax is near uniform (a 3x3 mean, largest weight
        # 0.24 on average), which would hide a tap or sub-pixel out of order; at 300x the
        # largest weight averages 0.71
        for leaf in ("weight", "bias"):
            w[f"refine.upsample.1.{leaf}"] = weights[f"refine.upsample.1.{leaf}"] * SHARPEN
    return w


def exports(d, variant="default", config=None):
    """Seeded weights of `variant` (or of the configuration `config`, a dict over the default),
    sharpened; its custom and standard exports with probes; the twin holding the same weights."""
    seeded = d / "seeded.safetensors"
    export = [str(RELEASE / "phasor-export"), "--variant", variant]
    if config is not None:
        (d / "config.json").write_text(json.dumps(config))
        export += ["--config", str(d / "config.json")]
    subprocess.run(
        export + [str(d / "seeded.onnx"), "--seed", "7", "--save-weights", str(seeded)], check=True, capture_output=True
    )
    weights = d / "sharpened.safetensors"
    save_file(sharpened(load_file(seeded)), weights)
    models = {}
    for form in ("custom", "standard"):
        models[form] = d / f"{form}.onnx"
        subprocess.run(
            export + [str(models[form]), "--ops", form, "--weights", str(weights), "--probes"],
            check=True,
            capture_output=True,
        )
    cfg = Config.from_dict(config, variant) if config is not None else Config.variant(variant)
    twin = PhasorNet(cfg).eval()
    twin.load_state_dict(load_file(weights), strict=True)
    return d, models, twin


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    return exports(tmp_path_factory.mktemp("twin"))


def stereo_pair(n, h, w, seed):
    """Smooth random texture, the right view shifted left by a disparity that varies by row."""
    rng = np.random.default_rng(seed)
    base = rng.uniform(0, 255, (n, 3, h // 4 + 2, (w + 64) // 4 + 2))
    tex = torch.nn.functional.interpolate(torch.from_numpy(base), scale_factor=4, mode="bicubic")
    tex = tex.clamp(0, 255).round().numpy()[..., :h, :]
    left = tex[..., 32 : 32 + w]
    right = np.empty_like(left)
    for y in range(h):
        shift = 4 + (24 * y) // h
        right[..., y, :] = tex[..., y, 32 - shift : 32 - shift + w]
    return left.astype(np.float32), right.astype(np.float32)


def run_twin(twin, left, right, dtype, volume=None, channels_last=False):
    """The twin's outputs and probes in `dtype`, as float64 arrays; `volume`: the finest refined
    volume (`c2f.cvr1`'s output) replaced by this array; `channels_last`: the images in that
    memory format, which the convs propagate and compute with other algorithms (other orders)."""
    model = twin.to(dtype)
    fmt = torch.channels_last if channels_last else torch.contiguous_format
    images = [torch.from_numpy(x).to(dtype).contiguous(memory_format=fmt) for x in (left, right)]
    hook = None
    if volume is not None:
        fed = torch.from_numpy(volume).to(dtype)
        hook = model.c2f.cvr1.register_forward_hook(lambda module, args, out: fed)
    try:
        with torch.no_grad():
            out = model(*images, probes=True)
    finally:
        if hook is not None:
            hook.remove()
    return {k: v.double().numpy() for k, v in out.items()}


def reads_the_volume(name):
    """Whether the tensor is computed from the finest volume (d_init, GCFRM and its output)."""
    return name in ("disparity", "disparity_init") or name.startswith("probe.refine.")


def one_ulp(a, rng):
    """Each value of the float32 array moved by one ulp, up or down at random."""
    up, down = np.nextafter(a, np.float32(np.inf)), np.nextafter(a, np.float32(-np.inf))
    return np.where(rng.random(a.shape) < 0.5, up, down)


def run_twin_noisy(twin, left, right, seed):
    """The float32 twin with each weight and input value moved by one float32 ulp, up or down at
    random: the same maths rounded otherwise from the first op on."""
    import copy

    rng = np.random.default_rng(seed)

    def nudge(a):
        return one_ulp(np.asarray(a, dtype=np.float32), rng)

    noisy = copy.deepcopy(twin).float()
    with torch.no_grad():
        for t in noisy.state_dict().values():
            if t.is_floating_point():
                t.copy_(torch.from_numpy(nudge(t.numpy())))
    return run_twin(noisy, nudge(left), nudge(right), torch.float32)


def peaks_and_gaps(volume):
    """Per position of a volume [N, D, H, W]: the first index of the largest hypothesis (as
    argmax and the SoftArgmin kernel take it) and the gap from it to the second largest."""
    top2 = np.partition(volume, -2, axis=1)[:, -2:]
    return volume.argmax(1)[:, None], top2[:, 1:2] - top2[:, 0:1]


def bound(reference, float32, name):
    """The tensor's tolerance against float64 (the module's docstring)."""
    own = np.abs(float32[name] - reference[name]).max()
    return 8 * own + np.abs(reference[name]).max() * 2.0**-20


def run_tract(model, left, right, d):
    inputs, outputs = d / "in", d / "out"
    inputs.mkdir(exist_ok=True)
    np.save(inputs / "left.npy", left)
    np.save(inputs / "right.npy", right)
    subprocess.run(
        [str(RELEASE / "phasor-test-graphs"), "--run", "tract", str(model), str(inputs), str(outputs)],
        check=True,
        capture_output=True,
    )
    return {p.stem: np.load(p).astype(np.float64) for p in outputs.glob("*.npy")}


def run_openvino(model, left, right):
    """OpenVINO's CPU plugin on the standard-op export, with symbolic N, H, W, at float32: its
    default on CPUs with bf16 support (these have AMX) is bf16, which moves the disparity by
    about half a pixel (docs/deploy.md)."""
    import openvino as ov

    core = ov.Core()
    m = core.read_model(str(model))
    for i in m.inputs:
        dims = i.get_partial_shape()
        assert [d.is_dynamic for d in dims] == [True, False, True, True], f"{i.get_any_name()}: {dims}"
    compiled = core.compile_model(m, "CPU", {"INFERENCE_PRECISION_HINT": "f32"})
    result = compiled({"left": left, "right": right})
    return {o.get_any_name(): np.asarray(result[o]).astype(np.float64) for o in compiled.outputs}


def run_ort(model, left, right, plugin):
    s = session(model, plugin)
    names = [o.name for o in s.get_outputs()]
    return {n: v.astype(np.float64) for n, v in zip(names, s.run(None, {"left": left, "right": right}), strict=True)}


def test_state_dict_is_the_saved_layout(setup):
    d, _, twin = setup
    saved = {k: tuple(v.shape) for k, v in load_file(d / "seeded.safetensors").items()}
    # BatchNorm's num_batches_tracked is a training counter; the export ignores it
    mine = {k: tuple(v.shape) for k, v in twin.state_dict().items() if not k.endswith("num_batches_tracked")}
    assert mine == saved
    assert sum(np.prod(s) for s in saved.values()) == 5_301_985


@pytest.mark.parametrize("n,h,w", CASES)
def test_twin_equals_the_export(setup, plugin, tmp_path, n, h, w):
    compare(setup, plugin, tmp_path, n, h, w, orders=True)


@pytest.mark.parametrize("variant", [v for v in VARIANTS if v != "default"])
def test_each_variant_equals_its_export(plugin, tmp_path, variant):
    # the paper's ablations and lite, each at the odd size: its parameters are the twin's, and
    # the twin and the export compute the same function (same tolerance as above)
    d = tmp_path / "export"
    d.mkdir()
    compare(exports(d, variant), plugin, tmp_path, 1, 67, 131)


def test_the_papers_full_soft_argmin_equals_its_export(plugin, tmp_path):
    # the default variant (the setup above) takes d_init over the 17 hypotheses around the
    # largest; the paper's soft-argmin over all of them is the twin's too (same tolerance as above)
    d = tmp_path / "export"
    d.mkdir()
    setup = exports(d, config={"d_init_window": 0})
    assert setup[2].cfg.d_init_window == 0
    compare(setup, plugin, tmp_path, 1, 67, 131)


@pytest.mark.parametrize("bad", [-1, 2**31, 8.0, True, "8"])
def test_a_d_init_window_that_is_not_a_whole_number_in_range_is_refused(bad):
    with pytest.raises(ValueError, match="d_init_window must be a whole number from 0 to 2\\^31 - 1"):
        Config.from_dict({"d_init_window": bad})


def compare(setup, plugin, tmp_path, n, h, w, orders=False):
    """Every runner against the twin; with `orders`, also the twin's own float32 evaluations in
    other rounding (the error model's test)."""
    _, models, twin = setup
    left, right = stereo_pair(n, h, w, seed=h + n)
    reference = run_twin(twin, left, right, torch.float64)
    float32 = run_twin(twin, left, right, torch.float32)
    names = list(OUTPUTS) + [k for k in reference if k.startswith("probe.")]
    assert len(names) == 4 + PROBES_EXPECTED
    for name, s in zip(OUTPUTS, (1, twin.cfg.refine_scale, 2, 4), strict=True):
        assert reference[name].shape == (n, 1, -(-h // s), -(-w // s))
        # seeded weights give 0.05 px; the final disparity must vary by 20 px, the per-scale
        # ones (lite's coarse 1/4 map saturates near 10 px) by 5
        least = 20 if name == "disparity" else 5
        assert reference[name].std() >= least, f"{name}: std {reference[name].std():.1f} px, a flat map"
    peak, gap = peaks_and_gaps(reference["probe.c2f.cvr1"])
    ambiguous = gap <= 2 * bound(reference, float32, "probe.c2f.cvr1")
    runners = {
        "onnxruntime custom": run_ort(models["custom"], left, right, plugin),
        "onnxruntime standard": run_ort(models["standard"], left, right, None),
        "tract custom": run_tract(models["custom"], left, right, tmp_path),
        "openvino standard": run_openvino(models["standard"], left, right),
    }
    if orders:
        runners["twin float32, 1-ulp noise"] = run_twin_noisy(twin, left, right, seed=h + n)
        runners["twin float32, channels-last"] = run_twin(twin, left, right, torch.float32, channels_last=True)
    worst, flips = {}, {}
    for runner, got in runners.items():
        assert set(names) <= set(got), f"{runner}: missing {set(names) - set(got)}"
        volume = got["probe.c2f.cvr1"]
        if twin.cfg.d_init_window > 0:
            flipped = peaks_and_gaps(volume)[0] != peak
            wrong = int((flipped & ~ambiguous).sum())
            assert wrong == 0, f"{runner}: d_init's peak differs from float64's at {wrong} unambiguous positions"
            flips[runner] = int(flipped.sum())
        fed = (run_twin(twin, left, right, torch.float64, volume), run_twin(twin, left, right, torch.float32, volume))
        for name in names:
            ref, f32 = fed if reads_the_volume(name) else (reference, float32)
            assert got[name].shape == ref[name].shape, f"{runner} {name}: {got[name].shape} vs {ref[name].shape}"
            err = np.abs(got[name] - ref[name]).max()
            limit = bound(ref, f32, name)
            worst[(runner, name)] = err / limit
            given = " given its own volume" if reads_the_volume(name) else ""
            assert err <= limit, f"{runner} {name} at {n}x3x{h}x{w}: {err:.3g} from float64{given}, bound {limit:.3g}"
    print("largest err/bound:", max(worst.items(), key=lambda kv: kv[1]))
    print(f"ambiguous: {int(ambiguous.sum())} of {ambiguous.size} positions; peaks flipped: {flips}")


def window_sensitivity(volume, window):
    """Per position: sum_k p_k |k - d| over d_init's window (p its softmax, d its mean). If every
    hypothesis moves by at most D and the peak stays, each p_k moves by at most (e^2D - 1) p_k,
    so d_init by at most (e^2D - 1) times this."""
    k = np.arange(volume.shape[1]).reshape(1, -1, 1, 1)
    inside = np.abs(k - volume.argmax(1)[:, None]) <= window
    x = np.where(inside, volume, -np.inf)
    p = np.exp(x - x.max(1, keepdims=True))
    p /= p.sum(1, keepdims=True)
    d = (p * k).sum(1, keepdims=True)
    return (p * np.abs(k - d)).sum(1, keepdims=True)


def test_a_volume_within_its_bound_flips_only_ambiguous_peaks(setup):
    # today's failure, reproduced on any host: the finest volume moved as another order's rounding
    # moves it (one float32 ulp per entry; then the worst case within its bound B, the top two of
    # the most ambiguous position pushed towards each other by B each) changes d_init at no
    # unambiguous position beyond its error model, (e^2D - 1) sum_k p_k |k - d| for a move D.
    # The old comparison (8x the float32 twin's largest error, no ambiguous set) fails on the
    # worst case, as it failed on Host C.
    _, _, twin = setup
    left, right = stereo_pair(1, 67, 131, seed=68)
    reference = run_twin(twin, left, right, torch.float64)
    float32 = run_twin(twin, left, right, torch.float32)
    volume = reference["probe.c2f.cvr1"]
    peak, gap = peaks_and_gaps(volume)
    volume_bound = bound(reference, float32, "probe.c2f.cvr1")
    ambiguous = gap <= 2 * volume_bound
    assert 0 < ambiguous.sum() < 0.01 * ambiguous.size, f"{int(ambiguous.sum())} ambiguous positions"
    crop = (slice(None), slice(None), slice(0, 67), slice(0, 131))
    sensitivity = window_sensitivity(volume, twin.cfg.d_init_window)[crop]

    rng = np.random.default_rng(5)

    def one_ulp_each(v):
        return one_ulp(v.astype(np.float32), rng).astype(np.float64)

    # the ambiguous position whose second peak lies farthest from its first
    second = np.argsort(volume, axis=1)[:, -2:-1]
    distance = np.where(ambiguous[crop], np.abs(second - peak)[crop], -1)
    at = np.unravel_index(distance.argmax(), distance.shape)
    p1, p2 = peak[at], second[at]
    assert abs(int(p1) - int(p2)) > twin.cfg.d_init_window, "no ambiguous position whose peaks lie a window apart"

    def worst_case(v):
        v = v.copy()
        n, _, y, x = at
        push = volume_bound * (1 - 2**-10)  # within B, and past half the gap (gap <= 2B)
        v[n, p1, y, x] -= push
        v[n, p2, y, x] += push
        return v

    old_bound = bound(reference, float32, "disparity_init")
    for change in (one_ulp_each, worst_case):
        moved_volume = change(volume)
        move = np.abs(moved_volume - volume).max()
        assert 0 < move <= volume_bound, change.__name__
        moved = run_twin(twin, left, right, torch.float64, moved_volume)
        flipped = (peaks_and_gaps(moved_volume)[0] != peak)[crop]
        assert not (flipped & ~ambiguous[crop]).any(), change.__name__
        steady = ~ambiguous[crop]
        err = np.abs(moved["disparity_init"] - reference["disparity_init"])
        # float64's own rounding of a 17-term softmax: 1e-12 px
        allowed = np.expm1(2 * move) * sensitivity + 1e-12
        assert (err[steady] <= allowed[steady]).all(), f"{change.__name__}: {(err - allowed)[steady].max():.3g} over"
        if change is worst_case:
            assert flipped.sum() == 1 and flipped[at], "the worst case flips its own position"
            jump = err.max()
            assert jump > max(1.0, old_bound), f"a flip a window away moves d_init by whole pixels, not {jump:.3g}"


def test_convex_upsampling_takes_the_taps_its_mask_names():
    # the twin's convex combination against numpy: a mask that names one tap per sub-pixel moves
    # that neighbour (edge-padded) into place; an even mask gives the 3x3 mean
    from phasornet.refine import convex_combination

    rng = np.random.default_rng(3)
    d = rng.uniform(0, 100, (2, 1, 5, 7))
    padded = np.pad(d, ((0, 0), (0, 0), (1, 1), (1, 1)), mode="edge")
    picks = rng.integers(0, 9, (2, 4, 5, 7))  # a tap for each sub-pixel of each pixel
    mask = np.full((2, 9, 4, 5, 7), -1e4)
    np.put_along_axis(mask, picks[:, None], 0.0, axis=1)
    got = convex_combination(torch.from_numpy(d), torch.from_numpy(mask.reshape(2, 36, 5, 7))).numpy()
    want = np.empty((2, 1, 10, 14))
    for b, p, y, x in np.ndindex(2, 4, 5, 7):
        ky, kx = divmod(picks[b, p, y, x], 3)
        want[b, 0, 2 * y + p // 2, 2 * x + p % 2] = padded[b, 0, y + ky, x + kx]
    np.testing.assert_array_equal(got, want)  # exp(-1e4) is 0 in float64: an exact pick
    even = convex_combination(torch.from_numpy(d), torch.zeros(2, 36, 5, 7, dtype=torch.float64)).numpy()
    box = sum(padded[..., ky : ky + 5, kx : kx + 7] for ky in range(3) for kx in range(3)) / 9
    # float64 means of nine values of up to 100 round near 1e-14; a wrong tap moves them by units
    np.testing.assert_allclose(even, np.repeat(np.repeat(box, 2, -2), 2, -1), rtol=1e-12)
