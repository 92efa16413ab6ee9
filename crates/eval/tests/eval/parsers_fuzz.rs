//! Property-based fuzzing of the disparity readers (PFM, npy, KITTI PNG) on mutated and forged
//! files: a reader returns a disparity or an error, never panics, and never allocates more than
//! the file or the pixel limit allows.
//!
//! The README's test command runs the default number of cases per property (proptest's 256); the
//! long campaign in docs/eval.md sets `PROPTEST_CASES`.

use std::path::Path;

use phasor_eval::formats::{self, Disparity, MAX_PIXELS};
use proptest::prelude::*;

fn sample(w: usize, h: usize, seed: u32) -> Disparity {
    let data = (0..w * h)
        .map(
            |i| match (i as u32).wrapping_mul(2654435761).wrapping_add(seed) % 7 {
                0 => f32::INFINITY,
                k => k as f32 * 3.25,
            },
        )
        .collect();
    Disparity::new(w, h, data)
}

/// A valid file of each format, as bytes.
fn encoded(ext: &str, w: usize, h: usize, seed: u32) -> Vec<u8> {
    let path = Path::new("x").with_extension(ext);
    formats::encode_disparity(&path, &sample(w, h, seed)).unwrap()
}

#[derive(Clone, Debug)]
enum Mutation {
    Flip(usize, u8),
    Truncate(usize),
    Insert(usize, Vec<u8>),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        (any::<usize>(), any::<u8>()).prop_map(|(i, b)| Mutation::Flip(i, b)),
        any::<usize>().prop_map(Mutation::Truncate),
        (any::<usize>(), prop::collection::vec(any::<u8>(), 1..24))
            .prop_map(|(i, v)| Mutation::Insert(i, v)),
    ]
}

fn apply(mut bytes: Vec<u8>, ms: &[Mutation]) -> Vec<u8> {
    for m in ms {
        let n = bytes.len().max(1);
        match m {
            Mutation::Flip(i, b) => {
                if !bytes.is_empty() {
                    bytes[i % n] ^= b;
                }
            }
            Mutation::Truncate(i) => bytes.truncate(i % n),
            Mutation::Insert(i, v) => {
                let at = i % n;
                let at = at.min(bytes.len());
                bytes.splice(at..at, v.iter().copied());
            }
        }
    }
    bytes
}

/// Reads `bytes` as a file of extension `ext`; checks what a successful read returns.
fn read_checked(dir: &Path, ext: &str, bytes: &[u8]) -> Result<(), TestCaseError> {
    let path = dir.join(format!("case.{ext}"));
    std::fs::write(&path, bytes).unwrap();
    if let Ok(d) = formats::read_disparity(&path) {
        prop_assert_eq!(d.data.len(), d.width * d.height);
        prop_assert!(d.width * d.height <= MAX_PIXELS);
        // a successful read of a file holds its pixels: no reader invents data
        prop_assert!(d.data.len() <= bytes.len());
    }
    Ok(())
}

proptest! {
    #[test]
    fn mutated_files_read_or_fail_cleanly(
        ext in prop::sample::select(vec!["pfm", "npy", "png"]),
        w in 1usize..24, h in 1usize..24, seed in any::<u32>(),
        ms in prop::collection::vec(mutation(), 1..6),
    ) {
        let dir = tempfile::tempdir().unwrap();
        let bytes = apply(encoded(ext, w, h, seed), &ms);
        read_checked(dir.path(), ext, &bytes)?;
    }

    #[test]
    fn forged_pfm_headers_read_or_fail_cleanly(
        magic in prop::sample::select(vec!["Pf", "PF", "P5", ""]),
        w in prop_oneof![0u64..70, any::<u64>(), Just(u64::MAX), Just(1 << 32)],
        h in prop_oneof![0u64..70, any::<u64>(), Just(u64::MAX), Just(1 << 31)],
        scale in prop::sample::select(vec!["-1", "1", "0", "nan", "-inf", "x", "-1e-40"]),
        body in 0usize..20000,
    ) {
        let dir = tempfile::tempdir().unwrap();
        let mut bytes = format!("{magic}\n{w} {h}\n{scale}\n").into_bytes();
        bytes.resize(bytes.len() + body, 0x3f);
        read_checked(dir.path(), "pfm", &bytes)?;
    }

    #[test]
    fn forged_npy_headers_read_or_fail_cleanly(
        dims in prop::collection::vec(prop_oneof![0u64..70, any::<u64>(), Just(1 << 61), Just(1 << 32)], 0..5),
        descr in prop::sample::select(vec!["<f4", "<f8", ">f4", "<i8", "|u1"]),
        version in 0u8..5,
        body in 0usize..20000,
    ) {
        let dir = tempfile::tempdir().unwrap();
        let shape: Vec<String> = dims.iter().map(|d| d.to_string()).collect();
        let header = format!(
            "{{'descr': '{descr}', 'fortran_order': False, 'shape': ({},), }}\n",
            shape.join(", ")
        );
        let mut bytes = b"\x93NUMPY".to_vec();
        bytes.extend([version, 0]);
        if version == 1 {
            bytes.extend((header.len() as u16).to_le_bytes());
        } else {
            bytes.extend((header.len() as u32).to_le_bytes());
        }
        bytes.extend(header.as_bytes());
        bytes.resize(bytes.len() + body, 0x40);
        read_checked(dir.path(), "npy", &bytes)?;
    }

    #[test]
    fn forged_png_sizes_are_refused_before_decoding(w in 1u32..u32::MAX, h in 1u32..u32::MAX) {
        // an IHDR that declares w x h over a tiny IDAT: the limits refuse what would not fit
        let dir = tempfile::tempdir().unwrap();
        let mut png = encoded("png", 2, 2, 1);
        png[16..20].copy_from_slice(&w.to_be_bytes());
        png[20..24].copy_from_slice(&h.to_be_bytes());
        let crc = crc32(&png[12..29]);
        png[29..33].copy_from_slice(&crc.to_be_bytes());
        read_checked(dir.path(), "png", &png)?;
    }
}

/// The PNG chunk CRC (ISO 3309), so that a forged IHDR passes the decoder's checksum.
fn crc32(bytes: &[u8]) -> u32 {
    let mut c = !0u32;
    for &b in bytes {
        c ^= b as u32;
        for _ in 0..8 {
            c = if c & 1 != 0 {
                0xEDB8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
        }
    }
    !c
}
