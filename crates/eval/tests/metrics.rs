//! Metrics on constructed cases whose answers are known exactly.

use phasor_eval::metrics::{combine, edge_region, evaluate};
use phasor_eval::Disparity;

fn constant(w: usize, h: usize, v: f32) -> Disparity {
    Disparity::new(w, h, vec![v; w * h])
}

#[test]
fn d1_counts_errors_over_3px_and_5_percent() {
    // 100x100 at 10 px: 7% of pixels off by 4 (D1), 5% off by 2.5 (not D1: under 3 px)
    let gt = constant(100, 100, 10.0);
    let mut pred = gt.clone();
    for i in 0..700 {
        pred.data[i * 13 % 10_000] += 4.0;
    }
    let mut extra = 0;
    for i in 0..10_000 {
        if pred.data[i] == 10.0 && extra < 500 {
            pred.data[i] -= 2.5;
            extra += 1;
        }
    }
    let m = evaluate(&pred, &gt, None).unwrap();
    assert_eq!(m.pixels, 10_000);
    assert!((m.d1 - 7.0).abs() < 1e-9, "{}", m.d1);
    let bad: Vec<f64> = m.bad.iter().map(|b| b.1).collect();
    assert_eq!(bad, vec![12.0, 12.0, 12.0, 7.0, 0.0]);
    assert!((m.epe - (700.0 * 4.0 + 500.0 * 2.5) / 10_000.0).abs() < 1e-9);
    assert!((m.rms - ((700.0 * 16.0 + 500.0 * 6.25) / 10_000.0f64).sqrt()).abs() < 1e-9);
}

#[test]
fn the_5_percent_rule_matters_at_large_disparities() {
    // an error of 4 px at 100 px is 4%: not D1; at 50 px it is 8%: D1
    let gt = Disparity::new(2, 1, vec![100.0, 50.0]);
    let pred = Disparity::new(2, 1, vec![104.0, 54.0]);
    assert_eq!(evaluate(&pred, &gt, None).unwrap().d1, 50.0);
}

#[test]
fn invalid_truth_and_masks_are_excluded_and_bad_predictions_count() {
    let mut gt = constant(10, 10, 5.0);
    for i in 0..10 {
        gt.data[i] = f32::INFINITY; // the first row is unknown
    }
    let mut pred = gt.clone();
    pred.data[0] = 1000.0; // over unknown truth: ignored
    pred.data[15] = f32::NAN; // over known truth: an infinite error
    let m = evaluate(&pred, &gt, None).unwrap();
    assert_eq!(m.pixels, 90);
    assert!(m.epe.is_infinite());
    assert!((m.d1 - 100.0 / 90.0).abs() < 1e-9);
    // a mask keeping only rows 5..10 leaves the NaN out
    let mask: Vec<bool> = (0..100).map(|i| i >= 50).collect();
    let m = evaluate(&pred, &gt, Some(&mask)).unwrap();
    assert_eq!((m.pixels, m.epe, m.d1), (50, 0.0, 0.0));
    let none = vec![false; 100];
    assert!(evaluate(&pred, &gt, Some(&none))
        .unwrap_err()
        .to_string()
        .contains("no valid ground-truth pixels"));
    assert!(evaluate(&constant(9, 10, 1.0), &gt, None)
        .unwrap_err()
        .to_string()
        .contains("prediction is 9x10 but ground truth is 10x10"));
}

#[test]
fn d1_edge_scores_pixels_within_3px_of_a_disparity_step() {
    // a step from 10 to 20 px between columns 49 and 50 of a 100x20 map
    let mut gt = constant(100, 20, 10.0);
    for y in 0..20 {
        for x in 50..100 {
            gt.data[y * 100 + x] = 20.0;
        }
    }
    let region = edge_region(&gt);
    let cols: Vec<usize> = (0..100).filter(|&x| region[x]).collect();
    assert_eq!(
        cols,
        (46..=53).collect::<Vec<_>>(),
        "edge columns 49, 50 dilated by 3"
    );
    // errors of 5 px on columns 0..10 (far) and on column 52 (near)
    let mut pred = gt.clone();
    for y in 0..20 {
        for x in (0..10).chain([52]) {
            pred.data[y * 100 + x] += 5.0;
        }
    }
    let m = evaluate(&pred, &gt, None).unwrap();
    assert_eq!(m.edge_pixels, 8 * 20);
    assert!((m.d1_edge - 100.0 / 8.0).abs() < 1e-9, "{}", m.d1_edge);
    assert!((m.d1 - 11.0).abs() < 1e-9);
}

#[test]
fn totals_are_pixel_weighted() {
    let gt = constant(10, 10, 10.0);
    let mut bad = gt.clone();
    bad.data.iter_mut().for_each(|v| *v += 5.0);
    let small = constant(5, 2, 10.0);
    let a = evaluate(&bad, &gt, None).unwrap(); // 100 px, all D1
    let b = evaluate(&small, &small, None).unwrap(); // 10 px, none
    let t = combine(&[a, b]).unwrap();
    assert_eq!(t.pixels, 110);
    assert!((t.d1 - 100.0 * 100.0 / 110.0).abs() < 1e-9);
    assert!((t.epe - 5.0 * 100.0 / 110.0).abs() < 1e-9);
}
