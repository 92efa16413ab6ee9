//! Small graphs with seeded weights, for the cross-runtime tests and the Python tests' zoo.

use phasor_graph::{ConvOpts, DType, Dim, Graph, Result, Tensor, Value};
use phasor_ops::wavelet::Wavelet;
use phasor_ops_onnx::OpForm;

use crate::Rng;

fn param(g: &mut Graph, rng: &mut Rng, leaf: &str, shape: &[usize], scale: f32) -> Result<Value> {
    let name = g.param_name(leaf);
    g.initializer(
        &name,
        Tensor::f32(shape, rng.vec(shape.iter().product(), scale)),
    )
}

pub fn nchw(g: &mut Graph, name: &str, c: usize) -> Result<Value> {
    g.input(
        name,
        DType::F32,
        &[Dim::sym("N"), c.into(), Dim::sym("H"), Dim::sym("W")],
    )
}

/// conv3x3 (+bias) -> LeakyReLU -> grouped strided conv -> ReLU -> ConvTranspose -> Sigmoid ->
/// 1x1 conv whose weight is computed at run time from the input.
pub fn conv_stack() -> Result<Graph> {
    let mut g = Graph::new("conv_stack");
    let mut rng = Rng::new(1);
    let x = nchw(&mut g, "x", 3)?;
    let w1 = param(&mut g, &mut rng, "conv1.weight", &[8, 3, 3, 3], 0.3)?;
    let b1 = param(&mut g, &mut rng, "conv1.bias", &[8], 0.1)?;
    let y = g.conv(x, w1, Some(b1), &ConvOpts::same(3))?;
    let y = g.leaky_relu(y, 0.1)?;
    let w2 = param(&mut g, &mut rng, "conv2.weight", &[8, 4, 3, 3], 0.3)?;
    let y = g.conv(y, w2, None, &ConvOpts::same(3).stride(2).groups(2))?;
    let y = g.relu(y)?;
    let w3 = param(&mut g, &mut rng, "up.weight", &[8, 4, 4, 4], 0.3)?;
    let b3 = param(&mut g, &mut rng, "up.bias", &[4], 0.1)?;
    let mut up = ConvOpts::valid().stride(2).pads(&[1, 1, 1, 1]);
    up.output_padding = vec![0, 0];
    let y = g.conv_transpose(y, w3, Some(b3), &up)?;
    let y = g.sigmoid(y)?;
    let w4 = param(&mut g, &mut rng, "mix.weight", &[2, 4, 1, 1], 0.5)?;
    let m = g.reduce_mean(x, &[0, 1, 2, 3], true)?;
    let s = g.sigmoid(m)?;
    let w4 = g.mul(w4, s)?;
    let y = g.conv(y, w4, None, &ConvOpts::valid())?;
    g.output(y, "y")?;
    Ok(g)
}

/// 1x1 convs that tract runs through phasor-ops' kernel (custom_ops/tract/src/pointwise_conv.rs),
/// with a bias and without, and to one channel, and beside them the 1x1 convs it leaves to
/// tract: strided, grouped, padded on both sides, after only and before only. Outputs in that
/// order.
pub fn pointwise_convs() -> Result<Graph> {
    let mut g = Graph::new("pointwise_convs");
    let mut rng = Rng::new(9);
    let x = nchw(&mut g, "x", 6)?;
    // one conv, its output under its name; a bias (`bias`) has shape[0] values
    let mut conv = |name: &str, x, shape: &[usize], bias: bool, opts: ConvOpts| {
        let w = param(&mut g, &mut rng, &format!("{name}.weight"), shape, 0.5)?;
        let b = bias
            .then(|| param(&mut g, &mut rng, &format!("{name}.bias"), &shape[..1], 0.3))
            .transpose()?;
        let y = g.conv(x, w, b, &opts)?;
        g.output(y, name)?;
        Ok::<_, phasor_graph::GraphError>(y)
    };
    let valid = ConvOpts::valid;
    let with_bias = conv("with_bias", x, &[5, 6, 1, 1], true, valid())?;
    let without_bias = conv("without_bias", with_bias, &[7, 5, 1, 1], false, valid())?;
    // one output channel: tract's conv holds a bias of one value as a scalar
    conv("to_one", x, &[1, 6, 1, 1], true, valid())?;
    conv(
        "strided",
        without_bias,
        &[4, 7, 1, 1],
        true,
        valid().stride(2),
    )?;
    conv(
        "grouped",
        without_bias,
        &[7, 1, 1, 1],
        false,
        valid().groups(7),
    )?;
    conv(
        "padded",
        x,
        &[3, 6, 1, 1],
        true,
        valid().pads(&[1, 1, 1, 1]),
    )?;
    // pads on one side only, [top, left, bottom, right]: after, then before
    conv(
        "padded_after",
        x,
        &[3, 6, 1, 1],
        true,
        valid().pads(&[0, 0, 1, 2]),
    )?;
    conv(
        "padded_before",
        x,
        &[2, 6, 1, 1],
        true,
        valid().pads(&[2, 1, 0, 0]),
    )?;
    Ok(g)
}

pub const ATTN_C: usize = 8;
pub const ATTN_HEADS: usize = 2;

/// A Restormer MDTA block: `x + project_out(attn(norm(x)))`, with the channel ("transposed")
/// attention `softmax(normalize(q) @ normalize(k)^T * temperature) @ v` per head.
pub fn channel_attention() -> Result<Graph> {
    let mut g = Graph::new("channel_attention");
    let mut rng = Rng::new(2);
    let (c, heads) = (ATTN_C, ATTN_HEADS);
    let x = nchw(&mut g, "x", c)?;
    let nhwc = g.transpose(x, &[0, 2, 3, 1])?;
    let lw = g.initializer(
        "norm.weight",
        Tensor::f32(&[c], (0..c).map(|i| 1.0 + 0.05 * i as f32).collect()),
    )?;
    let lb = param(&mut g, &mut rng, "norm.bias", &[c], 0.1)?;
    let n = g.layer_norm(nhwc, lw, Some(lb), -1, 1e-5)?;
    let n = g.transpose(n, &[0, 3, 1, 2])?;
    let wqkv = param(&mut g, &mut rng, "qkv.weight", &[3 * c, c, 1, 1], 0.4)?;
    let qkv = g.conv(n, wqkv, None, &ConvOpts::valid())?;
    let wdw = param(
        &mut g,
        &mut rng,
        "qkv_dwconv.weight",
        &[3 * c, 1, 3, 3],
        0.4,
    )?;
    let qkv = g.conv(qkv, wdw, None, &ConvOpts::same(3).groups(3 * c as i64))?;
    let parts = g.split(qkv, 1, &[c as i64; 3])?;
    let (nn, h, w) = (Dim::sym("N"), Dim::sym("H"), Dim::sym("W"));
    let hw = &h * &w;
    let heads_shape = [nn.clone(), heads.into(), (c / heads).into(), hw];
    let mut qkv3 = Vec::new();
    for p in parts {
        qkv3.push(g.reshape(p, &heads_shape)?);
    }
    let eps = g.scalar_f32(1e-12)?;
    let mut normed = Vec::new();
    for &t in &qkv3[..2] {
        let l2 = g.reduce_l2(t, &[-1], true)?;
        let l2 = g.max(l2, eps)?;
        normed.push(g.div(t, l2)?);
    }
    let kt = g.transpose(normed[1], &[0, 1, 3, 2])?;
    let logits = g.matmul(normed[0], kt)?;
    let temp = g.initializer("temperature", Tensor::f32(&[heads, 1, 1], vec![1.5, 0.75]))?;
    let logits = g.mul(logits, temp)?;
    let attn = g.softmax(logits, -1)?;
    let out = g.matmul(attn, qkv3[2])?;
    let out = g.reshape(out, &[nn, c.into(), h, w])?;
    let wp = param(&mut g, &mut rng, "project_out.weight", &[c, c, 1, 1], 0.4)?;
    let out = g.conv(out, wp, None, &ConvOpts::valid())?;
    let y = g.add(x, out)?;
    g.output(y, "y")?;
    Ok(g)
}

pub fn phase_only_graph(form: OpForm) -> Result<Graph> {
    phase_only_with_epsilon(form, phasor_ops::phase_only::DEFAULT_EPSILON)
}

/// PhaseOnly of an [N, C, H, W] input with a given `epsilon` attribute.
pub fn phase_only_with_epsilon(form: OpForm, epsilon: f32) -> Result<Graph> {
    let mut g = Graph::new(&format!("phase_only_{}", form.name()));
    let x = g.input(
        "x",
        DType::F32,
        &[Dim::sym("N"), Dim::sym("C"), Dim::sym("H"), Dim::sym("W")],
    )?;
    let y = phasor_ops_onnx::phase_only(&mut g, x, epsilon, form)?;
    g.output(y, "y")?;
    Ok(g)
}

/// `Dwt2` of x, each subband an output, and `Idwt2` of them. The standard-op form needs a fixed
/// channel count (its depthwise weights are per channel).
pub fn wavelet_graph(wavelet: &str, channels: usize, form: OpForm) -> Result<Graph> {
    let mut g = Graph::new(&format!("wavelet_{wavelet}_{}", form.name()));
    let x = g.input(
        "x",
        DType::F32,
        &[Dim::sym("N"), channels.into(), Dim::sym("H"), Dim::sym("W")],
    )?;
    let w = Wavelet::new(wavelet, "zero", "Dwt2").map_err(|e| g.begin("Dwt2").err(e.message))?;
    let bands = phasor_ops_onnx::dwt2(&mut g, x, &w, form)?;
    let y = phasor_ops_onnx::idwt2(&mut g, bands, &w, form)?;
    for (b, name) in bands.iter().zip(["ll", "lh", "hl", "hh"]) {
        g.output(*b, name)?;
    }
    g.output(y, "y")?;
    Ok(g)
}

/// Idwt2 alone, its four subbands free to differ in shape (to test the op's own check).
pub fn idwt_only_graph() -> Result<Graph> {
    let mut g = Graph::new("idwt_only");
    let mut bands = Vec::new();
    for name in ["ll", "lh", "hl", "hh"] {
        let s = |d: &str| Dim::sym(&format!("{d}_{name}"));
        bands.push(g.input(name, DType::F32, &[s("N"), s("C"), s("h"), s("w")])?);
    }
    phasor_ops_onnx::import_domain(&mut g);
    let ctx = g.begin("Idwt2");
    let attrs = vec![
        phasor_graph::attr_string("wavelet", "db3"),
        phasor_graph::attr_string("mode", "zero"),
    ];
    let out = vec![(
        DType::F32,
        vec![Dim::sym("N"), Dim::sym("C"), Dim::sym("Ho"), Dim::sym("Wo")],
    )];
    let y = g.emit(
        &ctx,
        phasor_ops::DOMAIN,
        &bands.iter().map(|b| Some(*b)).collect::<Vec<_>>(),
        attrs,
        out,
    )?[0];
    g.output(y, "y")?;
    Ok(g)
}

/// A Dwt2 node with an arbitrary wavelet attribute, bypassing the builder's own check.
pub fn dwt_with_attr(wavelet: &str) -> Result<Graph> {
    raw_op(
        "Dwt2",
        vec![phasor_graph::attr_string("wavelet", wavelet)],
        Some(phasor_ops::DOMAIN_VERSION),
    )
}

/// One `PhaseOnly` or `Dwt2` node on an [N, 1, H, W] input with the attributes given as they are,
/// in a model importing `ai.phasornet` at `domain_version` (or not at all).
pub fn raw_op(
    op: &str,
    attrs: Vec<phasor_graph::proto::AttributeProto>,
    domain_version: Option<i64>,
) -> Result<Graph> {
    let mut g = Graph::new("raw_op");
    let x = nchw(&mut g, "x", 1)?;
    if let Some(v) = domain_version {
        g.set_opset(phasor_ops::DOMAIN, v);
    }
    let ctx = g.begin(op);
    let (n, s) = if op == "Dwt2" {
        (
            4,
            vec![Dim::sym("N"), 1.into(), Dim::sym("h"), Dim::sym("w")],
        )
    } else {
        (1, g.shape(x).to_vec())
    };
    let outs = g.emit(
        &ctx,
        phasor_ops::DOMAIN,
        &[Some(x)],
        attrs,
        vec![(DType::F32, s); n],
    )?;
    g.output(outs[0], "y")?;
    Ok(g)
}

/// `ChannelLayerNorm(x, scale, bias)` with all three as graph inputs (x `[N, C, H, W]`, the
/// parameters `[C]`), so that tests pass any values. The custom node is emitted as it is, its
/// parameters' lengths free symbols, so that the kernel's own check meets mismatched parameters.
pub fn channel_layer_norm_graph(form: OpForm, epsilon: f32) -> Result<Graph> {
    let name = format!("channel_layer_norm_{}", form.name());
    let mut g = Graph::new(&name);
    let x = g.input(
        "x",
        DType::F32,
        &[Dim::sym("N"), Dim::sym("C"), Dim::sym("H"), Dim::sym("W")],
    )?;
    let (cs, cb) = match form {
        OpForm::Custom => (Dim::sym("Cs"), Dim::sym("Cb")),
        OpForm::Standard => (Dim::sym("C"), Dim::sym("C")),
    };
    let scale = g.input("scale", DType::F32, &[cs])?;
    let bias = g.input("bias", DType::F32, &[cb])?;
    let y = match form {
        OpForm::Custom => {
            phasor_ops_onnx::import_domain(&mut g);
            let ctx = g.begin("ChannelLayerNorm");
            let shape = g.shape(x).to_vec();
            g.emit(
                &ctx,
                phasor_ops::DOMAIN,
                &[Some(x), Some(scale), Some(bias)],
                vec![phasor_graph::attr_float("epsilon", epsilon)],
                vec![(DType::F32, shape)],
            )?[0]
        }
        OpForm::Standard => {
            phasor_ops_onnx::channel_layer_norm(&mut g, x, scale, bias, epsilon, form)?
        }
    };
    g.output(y, "y")?;
    Ok(g)
}

/// `SoftArgmin(x)` over `hypotheses` (fixed: the standard form's sums need it) with symbolic N,
/// H, W, hypotheses `step` apart, within `window` of the largest (0: all).
pub fn soft_argmin_graph(form: OpForm, hypotheses: usize, step: f32, window: u32) -> Result<Graph> {
    let mut g = Graph::new(&format!("soft_argmin_{}", form.name()));
    let x = nchw(&mut g, "x", hypotheses)?;
    let y = phasor_ops_onnx::soft_argmin(&mut g, x, step, window, form)?;
    g.output(y, "y")?;
    Ok(g)
}

/// `UpsampleVolume(x)` of `hypotheses` (fixed: the standard form's interleaving conv needs it)
/// with symbolic N, H, W.
pub fn upsample_volume_graph(form: OpForm, hypotheses: usize) -> Result<Graph> {
    let mut g = Graph::new(&format!("upsample_volume_{}", form.name()));
    let x = nchw(&mut g, "x", hypotheses)?;
    let y = phasor_ops_onnx::upsample_volume(&mut g, x, form)?;
    g.output(y, "y")?;
    Ok(g)
}

/// `DynamicConv3x3(x, w)`: x `[N, cin, H, W]` and the per-sample weight w `[N, cout, cin, 3, 3]`,
/// both inputs, N, H and W symbolic (the channels fixed: the standard form's reshapes need them).
pub fn dynamic_conv_graph(form: OpForm, cin: usize, cout: usize) -> Result<Graph> {
    let mut g = Graph::new(&format!("dynamic_conv_{}", form.name()));
    let x = nchw(&mut g, "x", cin)?;
    let w = g.input(
        "w",
        DType::F32,
        &[
            Dim::sym("N"),
            cout.into(),
            cin.into(),
            3i64.into(),
            3i64.into(),
        ],
    )?;
    let y = phasor_ops_onnx::dynamic_conv3x3(&mut g, x, w, form)?;
    g.output(y, "y")?;
    Ok(g)
}

/// Every graph the Python tests read, by file stem.
pub fn zoo() -> Result<Vec<(String, Graph)>> {
    let mut v = vec![
        ("conv_stack".to_string(), conv_stack()?),
        ("channel_attention".to_string(), channel_attention()?),
    ];
    for form in [OpForm::Custom, OpForm::Standard] {
        v.push((
            format!("phase_only_{}", form.name()),
            phase_only_graph(form)?,
        ));
        for eps in [1, 10] {
            v.push((
                format!("phase_only_eps{eps}_{}", form.name()),
                phase_only_with_epsilon(form, eps as f32)?,
            ));
        }
        v.push((
            format!("channel_layer_norm_{}", form.name()),
            channel_layer_norm_graph(form, phasor_ops::channel_layer_norm::DEFAULT_EPSILON)?,
        ));
        v.push((
            format!("channel_layer_norm_eps1_{}", form.name()),
            channel_layer_norm_graph(form, 1.0)?,
        ));
        // the model's finest volume: 192 hypotheses one pixel apart; the coarsest: 48, 4 apart
        for (d, step) in [(192, 1.0), (48, 4.0)] {
            v.push((
                format!("soft_argmin_d{d}_{}", form.name()),
                soft_argmin_graph(form, d, step, 0)?,
            ));
        }
        // d_init with a window (`d_init_window`); and one at 48 hypotheses 4 apart, so that a
        // window that counted in pixels instead of hypotheses would show
        for (d, step, window) in [(192, 1.0, 8), (48, 4.0, 3)] {
            v.push((
                format!("soft_argmin_d{d}_w{window}_{}", form.name()),
                soft_argmin_graph(form, d, step, window)?,
            ));
        }
        v.push((
            format!("upsample_volume_{}", form.name()),
            upsample_volume_graph(form, 24)?,
        ));
        v.push((
            format!("dynamic_conv_{}", form.name()),
            dynamic_conv_graph(form, 32, 24)?,
        ));
        for w in ["haar", "db2", "db3", "db4"] {
            v.push((
                format!("wavelet_{w}_{}", form.name()),
                wavelet_graph(w, 3, form)?,
            ));
        }
    }
    v.push(("idwt_only".into(), idwt_only_graph()?));
    v.push(("dwt_bad_wavelet".into(), dwt_with_attr("sym9")?));
    Ok(v)
}
