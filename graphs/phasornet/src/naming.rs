//! The graph's node and parameter names read as the paper's parts: the one table from a name to
//! its scope, its module of the figure, its component of the paper's efficiency table, and its
//! kind of op. `phasor bench` sums its per-node profile by these, and `phasor export --summary`
//! its parameters and FLOPs by [`scope`].

/// A parameter's or node's scope two levels deep (`feature.stages`, `refine.stream1`): the rows
/// of `phasor export --summary`.
pub fn scope(name: &str) -> String {
    let scope = name.split('/').next().unwrap_or(name);
    scope.split('.').take(2).collect::<Vec<_>>().join(".")
}

/// The paper's modules (its efficiency table: PAT, WQA, CDGA, the rest): PAT is all of
/// `feature`, its transformer blocks (`feature.stages`) apart from its stem and downsampling.
pub fn module(node: &str) -> &'static str {
    let scope = node.split('/').next().unwrap_or(node);
    if scope.starts_with("feature.stages") {
        "PAT blocks"
    } else if scope.starts_with("feature") {
        "PAT stem and downsampling"
    } else if scope.starts_with("cost_volume") || scope.starts_with("c2f") {
        "cost volume and C2FCVR"
    } else if scope.contains(".cdga") {
        "GCFRM CDGA"
    } else if scope.starts_with("refine")
        && (scope.contains(".block") || scope.contains("bottleneck"))
    {
        "GCFRM WQA blocks"
    } else if scope.starts_with("refine") {
        "GCFRM Stream-1 and fusion"
    } else {
        "input, output, layout"
    }
}

/// The paper's efficiency breakdown (its per-component table), where each component is the
/// cost of what its removal takes out: PAT (FFT/IFFT) is phi and its projection in the feature
/// blocks, WQA (DWT/IDWT) the wavelet transforms and subband convs of GCFRM's attention, CDGA the
/// gates, and the backbone everything else.
pub fn paper_component(node: &str) -> &'static str {
    let scope = node.rsplit_once('/').map_or(node, |(s, _)| s);
    let leaf = node.rsplit('/').next().unwrap_or(node);
    let wavelet = leaf.starts_with("Dwt2")
        || leaf.starts_with("Idwt2")
        || scope.ends_with(".dwt2")
        || scope.ends_with(".idwt2")
        || [".q_", ".k_", ".v_"].iter().any(|b| scope.contains(b));
    if scope.starts_with("feature.stages")
        && (leaf.starts_with("PhaseOnly")
            || scope.ends_with(".phase_only")
            || scope.contains(".phase_proj"))
    {
        "PAT (FFT/IFFT)"
    } else if scope.contains(".cdga") {
        "CDGA"
    } else if scope.starts_with("refine") && wavelet {
        "WQA (DWT/IDWT)"
    } else {
        "backbone"
    }
}

/// The op kinds of the paper's breakdown (docs/performance.md), from a node's name and op type.
/// Custom and standard-op exports sort alike: their lowerings keep the `phase_only`, `dwt2` and
/// `idwt2` scopes.
pub fn op_kind(node: &str, op: &str) -> &'static str {
    let scope = node.rsplit_once('/').map_or("", |(s, _)| s);
    let leaf = node.rsplit('/').next().unwrap_or(node);
    if op == "PhaseOnly" || scope.ends_with(".phase_only") || leaf.starts_with("PhaseOnly") {
        "PhaseOnly (FFT)"
    } else if matches!(op, "Dwt2" | "Idwt2")
        || scope.ends_with(".dwt2")
        || scope.ends_with(".idwt2")
        || leaf.starts_with("Dwt2")
        || leaf.starts_with("Idwt2")
    {
        "Dwt2/Idwt2 (wavelets)"
    } else if scope.contains(".odconv") {
        "CDC3"
    } else if matches!(op, "Conv" | "FusedConv" | "ConvTranspose" | "PointwiseConv")
        || leaf.starts_with("Conv")
    {
        "convs"
    } else if scope.contains(".attn") && !scope.contains(".attn.norm") {
        "attention maps"
    } else if matches!(op, "ReorderInput" | "ReorderOutput") {
        "layout (NCHWc reorders)"
    } else {
        "other (norms, activations, copies)"
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nodes_sort_into_the_papers_modules_and_components() {
        assert_eq!(module("feature.stages.2.3.ffn/Gelu"), "PAT blocks");
        assert_eq!(module("refine.decoder.1.cdga.conv/Conv"), "GCFRM CDGA");
        assert_eq!(module("refine.bottleneck.attn/Dwt2"), "GCFRM WQA blocks");
        assert_eq!(
            module("refine.stream1.stages.3.0/Conv"),
            "GCFRM Stream-1 and fusion"
        );
        assert_eq!(module("c2f.cvr1/Add"), "cost volume and C2FCVR");
        assert_eq!(
            paper_component("feature.stages.1.0.attn/PhaseOnly"),
            "PAT (FFT/IFFT)"
        );
        assert_eq!(
            paper_component("feature.stages.1.0.attn.phase_only/MatMul_2"),
            "PAT (FFT/IFFT)"
        );
        assert_eq!(
            paper_component("feature.stages.0.0.attn.phase_proj/Conv"),
            "PAT (FFT/IFFT)"
        );
        assert_eq!(paper_component("feature.stages.2.3.ffn/Gelu"), "backbone");
        assert_eq!(paper_component("feature.stem/Conv"), "backbone");
        assert_eq!(
            paper_component("refine.encoder.0.block.attn/Dwt2"),
            "WQA (DWT/IDWT)"
        );
        assert_eq!(
            paper_component("refine.bottleneck.attn.q_ll.depthwise/Conv"),
            "WQA (DWT/IDWT)"
        );
        // the standard-op form: the lowerings keep the transforms' scopes, and each of the four
        // ways a node is named as a wavelet transform is taken alone
        for wavelet_node in [
            "refine.encoder.0.block.attn/Idwt2",
            "refine.encoder.0.block.attn.dwt2/Conv_3",
            "refine.encoder.0.block.attn.idwt2/ConvTranspose",
        ] {
            assert_eq!(
                paper_component(wavelet_node),
                "WQA (DWT/IDWT)",
                "{wavelet_node}"
            );
        }
        // a wavelet transform outside GCFRM is not the paper's WQA
        assert_eq!(paper_component("feature.stem.dwt2/Conv"), "backbone");
        assert_eq!(paper_component("refine.bottleneck.attn/MatMul"), "backbone");
        assert_eq!(paper_component("refine.bottleneck.ffn/Conv"), "backbone");
        assert_eq!(
            paper_component("refine.decoder.2.cdga.odconv/MatMul"),
            "CDGA"
        );
        assert_eq!(paper_component("c2f/ReduceMax_3"), "backbone");
    }

    #[test]
    fn nodes_sort_into_the_papers_kinds() {
        let cases = [
            (
                "feature.stages.0.0.attn/PhaseOnly",
                "PhaseOnly",
                "PhaseOnly (FFT)",
            ),
            (
                "feature.stages.0.0.attn.phase_only/MatMul_2",
                "MatMul",
                "PhaseOnly (FFT)",
            ),
            (
                "refine.encoder.0.block.attn/Idwt2",
                "Idwt2",
                "Dwt2/Idwt2 (wavelets)",
            ),
            (
                "refine.encoder.0.block.attn.dwt2/Conv_3",
                "Conv",
                "Dwt2/Idwt2 (wavelets)",
            ),
            ("refine.decoder.0.cdga.odconv/MatMul", "MatMul", "CDC3"),
            (
                "refine.decoder.0.cdga.odconv.kernel_fc/Conv",
                "Conv",
                "CDC3",
            ),
            ("c2f.cvr2/LeakyRelu_nchwc", "Conv", "convs"),
            ("refine.input/Add", "PointwiseConv", "convs"),
            (
                "feature.stages.1.0.attn/Conv_2.matmul",
                "OptMatMul",
                "convs",
            ),
            (
                "feature.stages.1.0.attn/Softmax",
                "Softmax",
                "attention maps",
            ),
            (
                "feature.stages.1.0.attn.norm/Div",
                "Div",
                "other (norms, activations, copies)",
            ),
            (
                "ReorderOutput_token_12",
                "ReorderOutput",
                "layout (NCHWc reorders)",
            ),
        ];
        for (node, op, kind) in cases {
            assert_eq!(op_kind(node, op), kind, "{node}");
        }
    }

    #[test]
    fn scopes_are_two_levels_of_the_name() {
        assert_eq!(scope("feature.stages.2.3.ffn/Gelu"), "feature.stages");
        assert_eq!(scope("refine.stream1.stages.3.0.weight"), "refine.stream1");
        assert_eq!(scope("c2f/ReduceMax_3"), "c2f");
    }
}
