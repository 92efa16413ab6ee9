//! Exact counts of the default network, so that a dropped or resized block fails a test: the
//! parameter total and, derived by hand at a size that needs padding, the FLOPs of two blocks.
//! A change to them updates docs/architecture.md in the same commit (the Python test
//! `test_summary_is_the_documented_table` holds the table to `phasor-export --summary`).

use phasornet::{build, Config, ExportOptions, Weights};

fn flops_by_scope(h: i64, w: i64) -> Vec<(String, String, f64)> {
    let opts = ExportOptions {
        config: Config::default(),
        ops: phasor_ops::OpForm::Custom,
        size: None,
        probes: false,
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
