//! Property-based fuzzing of what `phasor-export` reads: safetensors files (header and data)
//! and configuration JSON. Each is accepted or refused with an error, never a panic; an accepted
//! configuration is within the ranges `Config::validate` states.
//!
//! The long campaign (docs/architecture.md) sets `PROPTEST_CASES`.

use phasornet::{Config, Weights};
use proptest::prelude::*;

fn json_number() -> impl Strategy<Value = String> {
    prop_oneof![
        (0u64..300).prop_map(|v| v.to_string()),
        any::<u64>().prop_map(|v| v.to_string()),
        any::<i64>().prop_map(|v| v.to_string()),
        any::<f64>().prop_map(|v| format!("{v:e}")),
        Just("1e30".to_string()),
        Just("-0".to_string()),
        Just("18446744073709551616".to_string()),
        Just("\"8\"".to_string()),
        Just("null".to_string()),
        Just("[1, 2, 4]".to_string()),
    ]
}

const FIELDS: [&str; 12] = [
    "max_disp",
    "feature_channels",
    "feature_blocks",
    "feature_heads",
    "ffn_factor",
    "cvr_channels",
    "cvr_full_channels",
    "refine_channels",
    "refine_heads",
    "stream1_channels",
    "odconv_kernels",
    "wavelet",
];

proptest! {
    #[test]
    fn configurations_validate_or_fail_cleanly(
        fields in prop::collection::vec((prop::sample::select(FIELDS.to_vec()), json_number()), 0..6),
    ) {
        let body: Vec<String> = fields.iter().map(|(k, v)| format!("\"{k}\": {v}")).collect();
        let text = format!("{{{}}}", body.join(", "));
        if let Ok(c) = serde_json::from_str::<Config>(&text) {
            if c.validate().is_ok() {
                prop_assert!(c.max_disp % 4 == 0 && (4..=1024).contains(&c.max_disp));
                prop_assert!((1..=128).contains(&c.feature_channels));
                prop_assert!(c.feature_blocks.iter().all(|b| (1..=8).contains(b)));
                prop_assert!(c.ffn_factor > 0.0 && c.ffn_factor <= 8.0);
                prop_assert!((1..=16).contains(&c.odconv_kernels));
            }
        }
    }

    #[test]
    fn safetensors_files_load_or_fail_cleanly(
        header_len in prop_oneof![0u64..400, any::<u64>()],
        dtype in prop::sample::select(vec!["F32", "F16", "BF16", "F64", "I64", "BOOL", "XX"]),
        shape in prop::collection::vec(prop_oneof![0u64..9, any::<u64>()], 0..4),
        offsets in (prop_oneof![0u64..64, any::<u64>()], prop_oneof![0u64..64, any::<u64>()]),
        data in prop::collection::vec(any::<u8>(), 0..64),
        honest_length in any::<bool>(),
    ) {
        let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
        let header = format!(
            "{{\"a.weight\":{{\"dtype\":\"{dtype}\",\"shape\":[{}],\"data_offsets\":[{},{}]}}}}",
            dims.join(","), offsets.0, offsets.1
        );
        let len = if honest_length { header.len() as u64 } else { header_len };
        let mut bytes = len.to_le_bytes().to_vec();
        bytes.extend(header.as_bytes());
        bytes.extend(&data);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("w.safetensors");
        std::fs::write(&path, &bytes).unwrap();
        let _ = Weights::from_file(&path);
    }
}
