//! Exact counts of the default network, so that a dropped or resized block fails a test: the
//! parameter total and, derived by hand at a size that needs padding, the FLOPs of two blocks.
//! A change to them updates docs/architecture.md in the same commit (the Python test
//! `test_summary_is_the_documented_table` holds the table to `phasor-export --summary`).

use phasornet::{build, Config, ExportOptions, Weights};

fn flops_by_scope(h: i64, w: i64) -> Vec<(String, String, f64)> {
    flops_in_form(h, w, phasor_ops_onnx::OpForm::Custom)
}

fn flops_in_form(h: i64, w: i64, ops: phasor_ops_onnx::OpForm) -> Vec<(String, String, f64)> {
    let opts = ExportOptions {
        config: Config::default(),
        ops,
        size: None,
        probes: false,
        peak: false,
    };
    let mut weights = Weights::seeded(0);
    let g = build(&opts, &mut weights).unwrap();
    let used = weights.finish().unwrap();
    let params: usize = used.iter().map(|(_, t)| t.len()).sum();
    assert_eq!(params, 5_301_985);
    g.node_flops(&|s| match s {
        "N" => Some(1),
        "H" => Some(h),
        "W" => Some(w),
        _ => None,
    })
}

fn sum_in(nodes: &[(String, String, f64)], scope: &str) -> f64 {
    nodes
        .iter()
        .filter(|(n, _, _)| n.starts_with(scope))
        .map(|(_, _, f)| f)
        .sum()
}

#[test]
fn stem_and_first_downsampling_flops_match_a_hand_derivation_at_a_padded_size() {
    // 67x131 is padded to 96x160 (the next multiples of 32) before the stem.
    let nodes = flops_by_scope(67, 131);
    let (hp, wp) = (96.0, 160.0);
    // stem: a 3x3 conv 3 -> C = 32 at full resolution, run on both views; 2 FLOPs per
    // multiply-add, 3 * 9 multiply-adds per output element
    let stem = 2.0 * (2.0 * 32.0 * hp * wp * 3.0 * 9.0);
    assert_eq!(sum_in(&nodes, "feature.stem"), stem);
    // the first stride-2 conv between levels: 3x3, C -> 2C at half resolution, both views
    let down0 = 2.0 * (2.0 * 64.0 * (hp / 2.0) * (wp / 2.0) * 32.0 * 9.0);
    assert_eq!(sum_in(&nodes, "feature.down.1"), down0);
}

#[test]
fn odconv_flops_match_a_hand_derivation_in_both_forms() {
    // each decoder level's ODConv is a 3x3 conv c -> c (c = 32 << level) at 1 / 2^level of the
    // padded size; the custom DynamicConv3x3 counts as its standard form's MatMul
    let (hp, wp) = (96.0, 160.0);
    for ops in [
        phasor_ops_onnx::OpForm::Custom,
        phasor_ops_onnx::OpForm::Standard,
    ] {
        let nodes = flops_in_form(67, 131, ops);
        for level in 0..3 {
            let c = (32 << level) as f64;
            let s = (1 << level) as f64;
            let conv = 2.0 * c * (hp / s) * (wp / s) * c * 9.0;
            let scope = format!("refine.decoder.{level}.cdga.odconv/");
            // plus the descriptor's folded fc, c -> 16 on the pooled 1x1 map
            let fc = 2.0 * 16.0 * c;
            assert_eq!(sum_in(&nodes, &scope), conv + fc, "{} {level}", ops.name());
        }
    }
}

#[test]
fn sides_are_padded_to_the_next_multiple_of_32() {
    for (side, padded) in [
        (1, 32),
        (31, 32),
        (32, 32),
        (33, 64),
        (67, 96),
        (375, 384),
        (1242, 1248),
    ] {
        assert_eq!(phasornet::padded_size(side), padded, "{side}");
    }
    assert_eq!(phasornet::PAD_MULTIPLE, 32);
}
