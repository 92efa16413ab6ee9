//! The builder: shape inference, build-time errors that name the node, and the ModelProto it emits.

use phasor_graph::{ConvOpts, DType, Dim, Graph, Tensor};
use prost::Message;

fn nchw(g: &mut Graph, c: i64) -> phasor_graph::Value {
    g.input(
        "x",
        DType::F32,
        &[Dim::sym("N"), c.into(), Dim::sym("H"), Dim::sym("W")],
    )
    .unwrap()
}

#[test]
fn a_channel_mismatch_fails_at_build_time_naming_the_node() {
    let mut g = Graph::new("bad");
    let x = nchw(&mut g, 3);
    let w = g
        .initializer(
            "block.conv.weight",
            Tensor::f32(&[8, 4, 3, 3], vec![0.0; 8 * 4 * 9]),
        )
        .unwrap();
    g.push_scope("block");
    let err = g.conv(x, w, None, &ConvOpts::same(3)).unwrap_err();
    assert_eq!(err.node, "block/Conv");
    assert_eq!(
        err.to_string(),
        "node `block/Conv` (Conv): input `x` has 3 channels but weight `block.conv.weight` [8, 4, 3, 3] with group 1 expects 4"
    );
}

#[test]
fn broadcasting_unequal_symbolic_dims_is_an_error() {
    let mut g = Graph::new("bad");
    let x = nchw(&mut g, 3);
    let w = g_weight(&mut g);
    let y = g.conv(x, w, None, &ConvOpts::same(3).stride(2)).unwrap();
    let err = g.add(x, y).unwrap_err();
    assert!(err.to_string().starts_with("node `Add` (Add): cannot broadcast shapes [N, 3, H, W] and [N, 3, floor((H + 1)/2), floor((W + 1)/2)]"), "{err}");
}

fn g_weight(g: &mut Graph) -> phasor_graph::Value {
    g.initializer("w", Tensor::f32(&[3, 3, 3, 3], vec![0.1; 81]))
        .unwrap()
}

#[test]
fn dtype_and_reshape_mistakes_are_caught() {
    let mut g = Graph::new("bad");
    let x = nchw(&mut g, 4);
    let idx = g.const_i64(&[0]).unwrap();
    assert!(g
        .add(x, idx)
        .unwrap_err()
        .to_string()
        .contains("differ in dtype"));
    let err = g
        .reshape(x, &[Dim::sym("N"), 3.into(), Dim::sym("H"), Dim::sym("W")])
        .unwrap_err();
    assert!(
        err.to_string()
            .contains("element counts 4*H*N*W and 3*H*N*W"),
        "{err}"
    );
    let err = g.matmul(x, x).unwrap_err();
    assert!(err.to_string().contains("inner dims differ"), "{err}");
}

#[test]
fn padding_to_a_multiple_of_32_then_cropping_is_proved_exact() {
    let mut g = Graph::new("pad");
    let x = nchw(&mut g, 3);
    let p = g
        .pad(
            x,
            &[0, 0, 0, 0, 0, 0, 31, 31],
            phasor_graph::PadMode::Edge,
            0.0,
        )
        .unwrap();
    let (h, w) = (Dim::sym("H"), Dim::sym("W"));
    let h32 = (&h + 31).div_floor(32) * 32;
    let w32 = (&w + 31).div_floor(32) * 32;
    let s = g
        .slice(
            p,
            &[(2, 0i64.into(), h32.clone()), (3, 0i64.into(), w32.clone())],
        )
        .unwrap();
    assert_eq!(g.shape(s), &[Dim::sym("N"), 3.into(), h32.clone(), w32]);
    // five stride-2 convs reach 1/32 exactly
    let mut y = s;
    for i in 0..5 {
        let wt = g
            .initializer(
                &format!("down{i}.weight"),
                Tensor::f32(&[3, 3, 3, 3], vec![0.0; 81]),
            )
            .unwrap();
        y = g.conv(y, wt, None, &ConvOpts::same(3).stride(2)).unwrap();
    }
    assert_eq!(g.dim(y, 2), (&h + 31).div_floor(32));
    let back = g
        .slice(
            s,
            &[(2, 0i64.into(), h.clone()), (3, 0i64.into(), Dim::sym("W"))],
        )
        .unwrap();
    assert_eq!(g.shape(back), g.shape(x));
}

#[test]
fn the_model_proto_carries_opsets_metadata_and_symbolic_dims() {
    let mut g = phasor_tests::phase_only_graph(phasor_ops_onnx::OpForm::Custom).unwrap();
    g.doc_string = "doc".into();
    g.metadata.push(("k".into(), "v".into()));
    let m = g.to_model().unwrap();
    assert_eq!(m.opset_version(""), Some(phasor_graph::DEFAULT_OPSET));
    assert_eq!(m.opset_version("ai.phasornet"), Some(1));
    assert_eq!(m.metadata("k"), Some("v"));
    let graph = m.graph.as_ref().unwrap();
    assert_eq!(graph.node[0].domain.as_deref(), Some("ai.phasornet"));
    let bytes = m.encode_to_vec();
    assert_eq!(
        phasor_onnx_proto::ModelProto::decode(bytes.as_slice()).unwrap(),
        m
    );
}

#[test]
fn conv_and_conv_transpose_check_their_bias_kernel_and_rank_alike() {
    let mut g = Graph::new("bad");
    let x = nchw(&mut g, 4);
    // Conv weight [8, 4, 3, 3]: the bias must be [8]; ConvTranspose weight [4, 6, 2, 2] with
    // group 1 makes 6 output channels, so its bias must be [6]
    let w = g
        .initializer("w", Tensor::f32(&[8, 4, 3, 3], vec![0.0; 8 * 4 * 9]))
        .unwrap();
    let wt = g
        .initializer("wt", Tensor::f32(&[4, 6, 2, 2], vec![0.0; 4 * 6 * 4]))
        .unwrap();
    let b6 = g
        .initializer("b6", Tensor::f32(&[6], vec![0.0; 6]))
        .unwrap();
    let b8 = g
        .initializer("b8", Tensor::f32(&[8], vec![0.0; 8]))
        .unwrap();
    let err = g.conv(x, w, Some(b6), &ConvOpts::same(3)).unwrap_err();
    assert_eq!(
        err.to_string(),
        "node `Conv` (Conv): bias `b6` has shape [6], expected [8]"
    );
    let y = g.conv(x, w, Some(b8), &ConvOpts::same(3)).unwrap();
    assert_eq!(g.shape(y)[1], Dim::from(8i64));
    let opts = ConvOpts::valid().stride(2);
    let err = g.conv_transpose(x, wt, Some(b8), &opts).unwrap_err();
    assert_eq!(
        err.to_string(),
        "node `ConvTranspose` (ConvTranspose): bias `b8` has shape [8], expected [6]"
    );
    let up = g.conv_transpose(x, wt, Some(b6), &opts).unwrap();
    assert_eq!(
        format!(
            "{:?}",
            g.shape(up)
                .iter()
                .map(|d| d.to_string())
                .collect::<Vec<_>>()
        ),
        r#"["N", "6", "2*H", "2*W"]"#
    );
    // a weight of another rank, and an input without spatial axes, for both
    let w3 = g
        .initializer("w3", Tensor::f32(&[8, 4, 3], vec![0.0; 96]))
        .unwrap();
    for e in [
        g.conv(x, w3, None, &ConvOpts::same(3)).unwrap_err(),
        g.conv_transpose(x, w3, None, &opts).unwrap_err(),
    ] {
        assert!(
            e.to_string()
                .contains("weight `w3` has shape [8, 4, 3] (rank 3), expected rank 4"),
            "{e}"
        );
    }
    let flat = g
        .input("v", DType::F32, &[Dim::sym("N"), 4.into()])
        .unwrap();
    assert!(g
        .conv_transpose(flat, wt, None, &opts)
        .unwrap_err()
        .to_string()
        .contains("input `v` has rank 2; ConvTranspose needs [N, C, spatial...]"));
}

#[test]
fn depth_to_space_needs_nchw_and_channels_that_fill_its_blocks() {
    let mut g = Graph::new("bad");
    let x = nchw(&mut g, 6);
    let err = g.depth_to_space(x, 2).unwrap_err();
    assert_eq!(
        err.to_string(),
        "node `DepthToSpace` (DepthToSpace): 6 channels do not divide into blocks of 2x2"
    );
    let flat = g.reshape(x, &[Dim::sym("N"), 6.into(), Dim::sym("H") * Dim::sym("W")]);
    let err = g.depth_to_space(flat.unwrap(), 1).unwrap_err();
    assert!(err.to_string().contains("needs NCHW"), "{err}");
    let y = g.depth_to_space(x, 1).unwrap();
    assert_eq!(g.shape(y), g.shape(x).to_vec().as_slice());
}
