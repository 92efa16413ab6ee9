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

/// A reproducible disparity map of piecewise-constant patches, with holes (NaN), smooth ramps
/// whose steps stay under the edge jump, and steps of exactly the edge jump.
fn patchy(w: usize, h: usize, seed: u64) -> Disparity {
    let mut s = seed;
    let mut next = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        s
    };
    let cells: Vec<f32> = (0..64).map(|_| (next() % 40) as f32).collect();
    let data = (0..w * h)
        .map(|i| {
            let (x, y) = (i % w, i / w);
            match next() % 50 {
                0 => f32::NAN,
                _ if x < 6 => 20.0 + 0.5 * y as f32, // a ramp: 0.5 px per row, no edge
                _ if x < 20 => (y % 2) as f32,       // rows alternating by exactly 1 px, no edge
                _ => cells[(y / 5 % 8) * 8 + x / 7 % 8],
            }
        })
        .collect();
    Disparity::new(w, h, data)
}

/// The module's definition, pixel by pixel: within Chebyshev distance 3 of a valid pixel whose
/// valid 4-neighbour differs from it by more than 1 px.
fn edge_region_by_definition(gt: &Disparity) -> Vec<bool> {
    let (w, h) = (gt.width as i64, gt.height as i64);
    let valid = |x: i64, y: i64| {
        x >= 0 && y >= 0 && x < w && y < h && gt.at(x as usize, y as usize).is_finite()
    };
    let is_edge = |x: i64, y: i64| {
        valid(x, y)
            && [(1, 0), (-1, 0), (0, 1), (0, -1)].iter().any(|(dx, dy)| {
                valid(x + dx, y + dy)
                    && (gt.at((x + dx) as usize, (y + dy) as usize) - gt.at(x as usize, y as usize))
                        .abs()
                        > 1.0
            })
    };
    (0..h)
        .flat_map(|y| (0..w).map(move |x| (x, y)))
        .map(|(x, y)| (-3..=3).any(|dy| (-3..=3).any(|dx| is_edge(x + dx, y + dy))))
        .collect()
}

#[test]
fn edge_region_equals_its_definition_on_irregular_maps() {
    for (w, h, seed) in [
        (37, 23, 1u64),
        (23, 37, 2),
        (64, 9, 3),
        (1, 12, 4),
        (12, 1, 5),
        (4, 4, 6),
    ] {
        let gt = patchy(w, h, seed);
        let want = edge_region_by_definition(&gt);
        assert_eq!(edge_region(&gt), want, "{w}x{h}");
        if w * h > 100 {
            let n = want.iter().filter(|&&e| e).count();
            assert!(
                n > 0 && n < w * h,
                "{w}x{h}: {n} edge pixels: the case must exercise both"
            );
        }
    }
}

#[test]
fn thresholds_are_strict() {
    // errors of exactly 0.5, 1, 2, 3 and 4 px fail no threshold equal to them; exactly 5% of the
    // truth is not D1 (80 px: 4 px, which is also over 3 px)
    let gt = Disparity::new(6, 1, vec![10.0, 10.0, 10.0, 10.0, 10.0, 80.0]);
    let pred = Disparity::new(6, 1, vec![10.5, 11.0, 12.0, 13.0, 14.0, 84.0]);
    let m = evaluate(&pred, &gt, None).unwrap();
    let pct = |k: f64| 100.0 * k / 6.0;
    let want = [
        (0.5, pct(5.0)),
        (1.0, pct(4.0)),
        (2.0, pct(3.0)),
        (3.0, pct(2.0)),
        (4.0, 0.0),
    ];
    for ((t, got), (wt, wv)) in m.bad.iter().zip(want) {
        assert_eq!(*t, wt);
        assert!((got - wv).abs() < 1e-9, "bad {t}: {got} vs {wv}");
    }
    // 14 vs 10 is D1 (4 > 3 and > 0.5); 13 vs 10 (exactly 3) and 84 vs 80 (exactly 5%) are not
    assert!((m.d1 - pct(1.0)).abs() < 1e-9, "{}", m.d1);
}

/// `a` above `b`, separated by three rows of `gap` (invalid truth): no edge, nor its 3-px
/// neighbourhood, crosses between them.
fn stack(a: &Disparity, b: &Disparity, gap: f32) -> Disparity {
    assert_eq!(a.width, b.width);
    let mut data = a.data.clone();
    data.extend(std::iter::repeat_n(gap, 3 * a.width));
    data.extend(&b.data);
    Disparity::new(a.width, a.height + 3 + b.height, data)
}

#[test]
fn totals_equal_scoring_the_images_as_one() {
    let gts = [patchy(30, 20, 7), patchy(30, 11, 8), patchy(30, 5, 9)];
    let preds: Vec<Disparity> = gts
        .iter()
        .enumerate()
        .map(|(k, g)| {
            let data = g
                .data
                .iter()
                .enumerate()
                .map(|(i, v)| v + ((i * 7 + k) % 11) as f32 * 0.9 - 3.0);
            Disparity::new(g.width, g.height, data.collect())
        })
        .collect();
    let mut each: Vec<_> = gts
        .iter()
        .zip(&preds)
        .map(|(g, p)| evaluate(p, g, None).unwrap())
        .collect();
    // an image without edges has no D1-edge (NaN) and must not spoil the total's
    let flat = constant(30, 4, 9.0);
    each.push(evaluate(&flat, &flat, None).unwrap());
    assert!(each[3].d1_edge.is_nan());
    let total = combine(&each).unwrap();
    let one = evaluate(
        &stack(
            &stack(&stack(&preds[0], &preds[1], 0.0), &preds[2], 0.0),
            &flat,
            0.0,
        ),
        &stack(
            &stack(&stack(&gts[0], &gts[1], f32::NAN), &gts[2], f32::NAN),
            &flat,
            f32::NAN,
        ),
        None,
    )
    .unwrap();
    assert_eq!(
        (total.pixels, total.edge_pixels),
        (one.pixels, one.edge_pixels)
    );
    let close = |a: f64, b: f64, what: &str| {
        assert!(
            (a - b).abs() < 1e-9 * b.abs().max(1.0),
            "{what}: {a} vs {b}"
        )
    };
    close(total.epe, one.epe, "epe");
    close(total.rms, one.rms, "rms");
    close(total.d1, one.d1, "d1");
    close(total.d1_edge, one.d1_edge, "d1_edge");
    for (a, b) in total.bad.iter().zip(&one.bad) {
        close(a.1, b.1, "bad");
    }
    // no edges anywhere: D1-edge is undefined, not 0
    let flat = evaluate(&constant(4, 4, 3.0), &constant(4, 4, 2.0), None).unwrap();
    assert!(combine(&[flat.clone(), flat]).unwrap().d1_edge.is_nan());
    assert!(combine(&[]).is_none());
}
