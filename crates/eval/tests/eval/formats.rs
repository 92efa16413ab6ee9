//! Disparity files: round trips, and bytes written by hand as the formats define them.

use phasor_eval::formats::*;

/// A folder for one test's files, removed when the test ends.
fn scratch() -> tempfile::TempDir {
    tempfile::Builder::new()
        .prefix("phasor-formats-")
        .tempdir()
        .unwrap()
}

/// Writes `bytes` to `path` and returns `read`'s error for them.
fn refusal(
    path: &std::path::Path,
    bytes: &[u8],
    read: fn(&std::path::Path) -> Result<Disparity, FormatError>,
) -> String {
    std::fs::write(path, bytes).unwrap();
    read(path).unwrap_err().to_string()
}

fn sample() -> Disparity {
    Disparity::new(3, 2, vec![1.5, 2.25, f32::INFINITY, 4.0, 0.0, 255.75])
}

#[test]
fn pfm_reads_hand_written_files_of_both_byte_orders_bottom_row_first() {
    let tmp = scratch();
    // 2x2, rows stored bottom to top: the file's first row is the image's last
    let values = [[3.0f32, 4.0], [1.0, 2.0]];
    for (magic_scale, le) in [("-1.0", true), ("1.0", false), ("-0.5", true)] {
        let mut bytes = format!("Pf\n2 2\n{magic_scale}\n").into_bytes();
        for row in values {
            for v in row {
                bytes.extend_from_slice(&if le { v.to_le_bytes() } else { v.to_be_bytes() });
            }
        }
        let p = tmp.path().join(format!("hand{magic_scale}.pfm"));
        std::fs::write(&p, bytes).unwrap();
        let d = read_pfm(&p).unwrap();
        assert_eq!((d.width, d.height), (2, 2));
        assert_eq!(d.data, vec![1.0, 2.0, 3.0, 4.0], "scale {magic_scale}");
    }
    // 3 channels: the first is read
    let mut bytes = b"PF\n1 1\n-1\n".to_vec();
    for v in [7.0f32, 8.0, 9.0] {
        bytes.extend_from_slice(&v.to_le_bytes());
    }
    let p = tmp.path().join("rgb.pfm");
    std::fs::write(&p, bytes).unwrap();
    assert_eq!(read_pfm(&p).unwrap().data, vec![7.0]);
}

#[test]
fn every_format_round_trips() {
    let tmp = scratch();
    for ext in ["pfm", "npy"] {
        let p = tmp.path().join(format!("rt.{ext}"));
        write_disparity(&p, &sample()).unwrap();
        assert_eq!(read_disparity(&p).unwrap(), sample(), "{ext}");
    }
    // each format's own writer and reader, whatever the file is called
    let p = tmp.path().join("rt.disp");
    write_pfm(&p, &sample()).unwrap();
    assert_eq!(read_pfm(&p).unwrap(), sample());
    write_npy(&p, &sample()).unwrap();
    assert_eq!(read_npy(&p).unwrap(), sample());
    // KITTI: 1/256 px steps; a valid 0 is written as 1/256, since 0 means unknown
    let kitti = vec![1.5, 2.25, f32::INFINITY, 4.0, 1.0 / 256.0, 255.75];
    write_kitti_png(&p, &sample()).unwrap();
    assert_eq!(read_kitti_png(&p).unwrap().data, kitti);
    let p = tmp.path().join("rt.png");
    write_disparity(&p, &sample()).unwrap();
    let d = read_disparity(&p).unwrap();
    assert_eq!(d.data, kitti);
}

#[test]
fn kitti_png_is_value_over_256_with_0_unknown() {
    let tmp = scratch();
    let raw: Vec<u16> = vec![0, 256, 1000, 65535];
    let img = image::ImageBuffer::<image::Luma<u16>, _>::from_raw(4, 1, raw).unwrap();
    let p = tmp.path().join("kitti.png");
    img.save(&p).unwrap();
    let d = read_kitti_png(&p).unwrap();
    assert_eq!(
        d.data,
        vec![f32::INFINITY, 1.0, 1000.0 / 256.0, 65535.0 / 256.0]
    );
    let rgb = image::RgbImage::new(2, 2);
    let p = tmp.path().join("rgb8.png");
    rgb.save(&p).unwrap();
    assert!(read_kitti_png(&p)
        .unwrap_err()
        .to_string()
        .contains("16-bit grayscale"));
}

#[test]
fn npy_header_is_a_numpy_header_aligned_to_64_bytes() {
    let tmp = scratch();
    let p = tmp.path().join("h.npy");
    write_npy(&p, &Disparity::new(2, 1, vec![1.0, 2.0])).unwrap();
    let b = std::fs::read(&p).unwrap();
    assert_eq!(&b[..8], b"\x93NUMPY\x01\x00");
    let hlen = u16::from_le_bytes([b[8], b[9]]) as usize;
    assert_eq!((10 + hlen) % 64, 0);
    let header = std::str::from_utf8(&b[10..10 + hlen]).unwrap();
    assert!(
        header.starts_with("{'descr': '<f4', 'fortran_order': False, 'shape': (1, 2)}"),
        "{header}"
    );
    assert!(header.ends_with('\n'));
}

#[test]
fn bad_files_name_the_file() {
    let tmp = scratch();
    let p = tmp.path().join("junk.pfm");
    std::fs::write(&p, b"P6\n1 1\n").unwrap();
    assert_eq!(
        read_disparity(&p).unwrap_err().to_string(),
        format!(
            "{}: not a PFM file: it does not start with Pf or PF",
            p.display()
        )
    );
    let p = tmp.path().join("short.pfm");
    std::fs::write(&p, b"Pf\n4 4\n-1\n\0\0\0\0").unwrap();
    assert!(read_disparity(&p)
        .unwrap_err()
        .to_string()
        .contains("needs 64 data bytes"));
    let p = tmp.path().join("x.tiff");
    assert!(read_disparity(&p)
        .unwrap_err()
        .to_string()
        .contains("unknown disparity format"));
    let p = tmp.path().join("missing.pfm");
    assert!(read_disparity(&p)
        .unwrap_err()
        .to_string()
        .starts_with(&format!("cannot read {}", p.display())));
}

#[test]
fn at_indexes_row_major_from_the_top_left() {
    let d = sample();
    let got: Vec<f32> = (0..2)
        .flat_map(|y| (0..3).map(move |x| (x, y)))
        .map(|(x, y)| d.at(x, y))
        .collect();
    assert_eq!(got, d.data);
    assert_eq!(d.at(0, 1), 4.0);
}

#[test]
fn pfm_headers_are_checked_token_by_token() {
    let tmp = scratch();
    let err = |name: &str, bytes: &[u8]| refusal(&tmp.path().join(name), bytes, read_pfm);
    assert!(err("e.pfm", b"").contains("not a PFM file: empty"));
    assert!(err("w.pfm", b"Pf\n").contains("no width"));
    assert!(err("h.pfm", b"Pf\n2").contains("no height"));
    assert!(err("s.pfm", b"Pf\n2 2\n  ").contains("no scale"));
    assert!(err("bw.pfm", b"Pf\nx 2\n-1\n").contains("bad width"));
    // the scale's sign is the byte order; zero and non-finite scales say nothing
    for scale in ["0", "-0.0", "inf", "-inf", "nan"] {
        let e = err("z.pfm", format!("Pf\n1 1\n{scale}\n\0\0\0\0").as_bytes());
        assert!(e.contains("scale must be non-zero"), "{scale}: {e}");
    }
}

#[test]
fn three_channel_pfm_reads_the_first_channel_of_each_pixel_and_needs_all_three() {
    let tmp = scratch();
    // 2x2, bottom row first; pixel (x, y) holds (10y + x, -1, -2)
    let mut bytes = b"PF\n2 2\n1\n".to_vec();
    for y in [1.0f32, 0.0] {
        for x in [0.0f32, 1.0] {
            for v in [10.0 * y + x, -1.0, -2.0] {
                bytes.extend_from_slice(&v.to_be_bytes());
            }
        }
    }
    let p = tmp.path().join("rgb.pfm");
    std::fs::write(&p, &bytes).unwrap();
    assert_eq!(read_pfm(&p).unwrap().data, vec![0.0, 1.0, 10.0, 11.0]);
    // one float per pixel is a third of the data a PF file needs
    let p = tmp.path().join("short-rgb.pfm");
    let e = refusal(&p, &bytes[..bytes.len() - 16], read_pfm);
    assert!(
        e.contains("2x2 PFM needs 48 data bytes, the file has 32"),
        "{e}"
    );
}

#[test]
fn sizes_up_to_the_pixel_limit_are_read_and_larger_headers_refused() {
    let tmp = scratch();
    // more pixels than 2 x 16384: a limit built from the side by any other rule refuses it
    let big = Disparity::new(
        400,
        300,
        (0..120_000).map(|i| (i % 25_600) as f32 / 128.0).collect(),
    );
    for ext in ["pfm", "npy", "png"] {
        let p = tmp.path().join(format!("big.{ext}"));
        write_disparity(&p, &big).unwrap();
        assert_eq!(read_disparity(&p).unwrap().width, 400, "{ext}");
    }
    assert_eq!(MAX_PIXELS, 1 << 28);
    let e = refusal(
        &tmp.path().join("forged.pfm"),
        b"Pf\n16384 16385\n-1\n",
        read_pfm,
    );
    assert!(
        e.contains("16384x16385 is more than the 268435456 pixels"),
        "{e}"
    );
}

#[test]
fn npy_versions_2_and_3_carry_a_four_byte_header_length() {
    let tmp = scratch();
    let p = tmp.path().join("v2.npy");
    for version in [2u8, 3] {
        let mut header = "{'descr': '<f4', 'fortran_order': False, 'shape': (1, 2), }".to_string();
        // numpy pads the header with spaces and a newline to a multiple of 64 bytes
        while !(12 + header.len() + 1).is_multiple_of(64) {
            header.push(' ');
        }
        header.push('\n');
        let mut bytes = b"\x93NUMPY".to_vec();
        bytes.extend([version, 0]);
        bytes.extend((header.len() as u32).to_le_bytes());
        bytes.extend(header.as_bytes());
        for v in [1.5f32, -2.0] {
            bytes.extend(v.to_le_bytes());
        }
        std::fs::write(&p, &bytes).unwrap();
        assert_eq!(
            read_npy(&p).unwrap(),
            Disparity::new(2, 1, vec![1.5, -2.0]),
            "version {version}"
        );
        // ten bytes: a version-1 header of length 0, which has no fields and no newline
        if version == 2 {
            let e = refusal(&p, b"\x93NUMPY\x01\x00\x00\x00", read_npy);
            assert!(e.contains("newline missing at end of header"), "{e}");
        }
        // cut inside the header length
        let e = refusal(&p, &bytes[..11], read_npy);
        assert!(
            e.contains("the header is cut short (the file has 11 bytes)"),
            "{e}"
        );
    }
}

/// A version-1 `.npy` of `header` (padded with spaces and a newline to 64 bytes, as numpy
/// pads) and `data`.
fn npy_bytes(header: &str, data: &[u8]) -> Vec<u8> {
    let mut header = header.to_string();
    while !(10 + header.len() + 1).is_multiple_of(64) {
        header.push(' ');
    }
    header.push('\n');
    let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
    bytes.extend((header.len() as u16).to_le_bytes());
    bytes.extend(header.as_bytes());
    bytes.extend(data);
    bytes
}

#[test]
fn npy_in_fortran_order_or_big_endian_reads_as_numpy_does() {
    let tmp = scratch();
    let p = tmp.path().join("f.npy");
    // a 2x3 map 1 2 3 / 4 5 6 stored column by column, as big-endian float64
    let columns: Vec<u8> = [1.0f64, 4.0, 2.0, 5.0, 3.0, 6.0]
        .iter()
        .flat_map(|v| v.to_be_bytes())
        .collect();
    let header = "{'descr': '>f8', 'fortran_order': True, 'shape': (2, 3), }";
    std::fs::write(&p, npy_bytes(header, &columns)).unwrap();
    assert_eq!(
        read_npy(&p).unwrap(),
        Disparity::new(3, 2, vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    );
    // the keys in another order, and a structured dtype whose field is named `shape`: the
    // header is read as Python reads it, not by searching its text for a key
    let rows: Vec<u8> = [1.0f32, 2.0].iter().flat_map(|v| v.to_le_bytes()).collect();
    let header = "{'shape': (1, 2), 'fortran_order': False, 'descr': '<f4'}";
    std::fs::write(&p, npy_bytes(header, &rows)).unwrap();
    assert_eq!(read_npy(&p).unwrap(), Disparity::new(2, 1, vec![1.0, 2.0]));
    let header = "{'descr': [('shape', '<f4')], 'fortran_order': False, 'shape': (1, 2), }";
    std::fs::write(&p, npy_bytes(header, &rows)).unwrap();
    let e = read_npy(&p).unwrap_err().to_string();
    assert!(
        e.contains("dtype [('shape', '<f4')]; float32 or float64 is read"),
        "{e}"
    );
    // data beyond the declared shape is not taken silently
    let extra: Vec<u8> = [1.0f32, 2.0, 3.0]
        .iter()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    let header = "{'descr': '<f4', 'fortran_order': False, 'shape': (1, 2), }";
    std::fs::write(&p, npy_bytes(header, &extra)).unwrap();
    let e = read_npy(&p).unwrap_err().to_string();
    assert!(e.contains("extra bytes"), "{e}");
    // a header that declares 2 GiB in a file of none: refused by its own numbers before
    // ndarray-npy allocates the shape
    let header = "{'descr': '<f8', 'fortran_order': False, 'shape': (16384, 16384), }";
    std::fs::write(&p, npy_bytes(header, &[])).unwrap();
    let e = read_npy(&p).unwrap_err().to_string();
    assert!(
        e.contains("16384x16384 needs 2147483648 data bytes, the file has 0"),
        "{e}"
    );
}
