//! Colour views of a disparity: the turbo map over a range that one speck cannot stretch, with a
//! colour bar below it that says what the colours mean.

use anyhow::Context;
use phasor_eval::Disparity;

/// The share of finite values below and above the default range: a map's own extremes are often
/// single wrong pixels, which would squeeze everything else into a few colours.
pub const CLIP_SHARE: f64 = 0.005;

/// The turbo colour map (a published polynomial approximation), t in 0..1.
pub fn turbo(t: f32) -> [u8; 3] {
    let t = t.clamp(0.0, 1.0) as f64;
    let poly = |c: [f64; 6]| c[0] + t * (c[1] + t * (c[2] + t * (c[3] + t * (c[4] + t * c[5]))));
    let r = poly([
        0.13572138,
        4.61539260,
        -42.66032258,
        132.13108234,
        -152.94239396,
        59.28637943,
    ]);
    let g = poly([
        0.09140261,
        2.19418839,
        4.84296658,
        -14.18503333,
        4.27729857,
        2.82956604,
    ]);
    let b = poly([
        0.10667330,
        12.64194608,
        -60.58204836,
        110.36276771,
        -89.90310912,
        27.34824973,
    ]);
    [r, g, b].map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8)
}

/// `LO:HI` for `--color-range`: finite, LO below HI.
pub fn parse_colour_range(text: &str) -> Result<(f32, f32), String> {
    let parts: Vec<&str> = text.split(':').collect();
    let values: Vec<f32> = match parts.as_slice() {
        [lo, hi] => [lo, hi]
            .iter()
            .map(|p| p.trim().parse::<f32>())
            .collect::<Result<_, _>>()
            .map_err(|e| format!("{text}: {e}"))?,
        _ => return Err(format!("{text}: expected LO:HI in pixels, e.g. 0:48")),
    };
    let (lo, hi) = (values[0], values[1]);
    if !(lo.is_finite() && hi.is_finite() && lo < hi) {
        return Err(format!("{text}: LO and HI must be finite, LO below HI"));
    }
    Ok((lo, hi))
}

/// A coloured disparity, ready to write.
pub struct View {
    pub png: Vec<u8>,
    pub lo: f32,
    pub hi: f32,
    /// Finite values outside `lo..=hi`, drawn in the end colours.
    pub clipped: usize,
    /// Whether the range was the map's own (its [`CLIP_SHARE`] quantiles), not a given one.
    pub own_range: bool,
}

impl View {
    /// What the tools print about the view's range.
    pub fn describe(&self, png: &std::path::Path) -> String {
        let mut s = format!(
            "{}: turbo colours span {:.2} px (blue) to {:.2} px (red)",
            png.display(),
            self.lo,
            self.hi
        );
        if self.own_range && self.clipped > 0 {
            s.push_str(&format!(
                "; the map's {:.1}% and {:.1}% quantiles, so {} pixels beyond them take the end \
                 colours (--color-range or --range fixes the span)",
                100.0 * CLIP_SHARE,
                100.0 * (1.0 - CLIP_SHARE),
                self.clipped
            ));
        }
        s
    }
}

/// A map's finite values, sorted: what [`quantile`] reads.
pub fn known_sorted(values: &[f32]) -> Vec<f32> {
    let mut finite: Vec<f32> = values.iter().copied().filter(|v| v.is_finite()).collect();
    finite.sort_by(f32::total_cmp);
    finite
}

/// The `q` quantile (nearest rank) of [`known_sorted`]'s values, or None with none.
pub fn quantile(sorted: &[f32], q: f64) -> Option<f32> {
    (!sorted.is_empty()).then(|| sorted[((sorted.len() - 1) as f64 * q).round() as usize])
}

/// The range a map gets without a given one: its finite values' [`CLIP_SHARE`] and
/// 1 - [`CLIP_SHARE`] quantiles (nearest rank), or 0..0 with none.
pub fn own_range(values: &[f32]) -> (f32, f32) {
    let finite = known_sorted(values);
    match (
        quantile(&finite, CLIP_SHARE),
        quantile(&finite, 1.0 - CLIP_SHARE),
    ) {
        (Some(lo), Some(hi)) => (lo, hi),
        _ => (0.0, 0.0),
    }
}

/// The turbo view of `d` over `range` (default [`own_range`]), unknown pixels black, with a
/// colour bar and its labels below the map when `legend` is set.
pub fn encode_colour(
    d: &Disparity,
    range: Option<(f32, f32)>,
    legend: bool,
) -> anyhow::Result<View> {
    let (lo, hi) = range.unwrap_or_else(|| own_range(&d.data));
    let span = (hi - lo).max(1e-6);
    let mut rgb = Vec::with_capacity(d.data.len() * 3);
    let mut clipped = 0;
    for &v in &d.data {
        if v.is_finite() && !(lo..=hi).contains(&v) {
            clipped += 1;
        }
        rgb.extend_from_slice(&if v.is_finite() {
            turbo((v - lo) / span)
        } else {
            [0, 0, 0]
        });
    }
    let mut height = d.height;
    if legend {
        let bar = legend_rows(d.width, lo, hi);
        height += bar.len() / (3 * d.width);
        rgb.extend_from_slice(&bar);
    }
    let mut png = Vec::new();
    use image::ImageEncoder;
    image::codecs::png::PngEncoder::new(&mut png)
        .write_image(
            &rgb,
            d.width as u32,
            height as u32,
            image::ExtendedColorType::Rgb8,
        )
        .context("encoding the colour view")?;
    Ok(View {
        png,
        lo,
        hi,
        clipped,
        own_range: range.is_none(),
    })
}

/// The legend's background grey and its text's.
const BACKGROUND: [u8; 3] = [24, 24, 24];
const INK: [u8; 3] = [235, 235, 235];

/// 5x7 glyphs, one row per byte (bit 4 the leftmost column), for the labels.
fn glyph(c: char) -> Option<[u8; 7]> {
    Some(match c {
        '0' => [0x0E, 0x11, 0x13, 0x15, 0x19, 0x11, 0x0E],
        '1' => [0x04, 0x0C, 0x04, 0x04, 0x04, 0x04, 0x0E],
        '2' => [0x0E, 0x11, 0x01, 0x02, 0x04, 0x08, 0x1F],
        '3' => [0x1E, 0x01, 0x01, 0x0E, 0x01, 0x01, 0x1E],
        '4' => [0x02, 0x06, 0x0A, 0x12, 0x1F, 0x02, 0x02],
        '5' => [0x1F, 0x10, 0x1E, 0x01, 0x01, 0x11, 0x0E],
        '6' => [0x06, 0x08, 0x10, 0x1E, 0x11, 0x11, 0x0E],
        '7' => [0x1F, 0x01, 0x02, 0x04, 0x08, 0x08, 0x08],
        '8' => [0x0E, 0x11, 0x11, 0x0E, 0x11, 0x11, 0x0E],
        '9' => [0x0E, 0x11, 0x11, 0x0F, 0x01, 0x02, 0x0C],
        '.' => [0x00, 0x00, 0x00, 0x00, 0x00, 0x0C, 0x0C],
        '-' => [0x00, 0x00, 0x00, 0x1F, 0x00, 0x00, 0x00],
        'p' => [0x00, 0x00, 0x1E, 0x11, 0x1E, 0x10, 0x10],
        'x' => [0x00, 0x00, 0x11, 0x0A, 0x04, 0x0A, 0x11],
        ' ' => [0; 7],
        _ => return None,
    })
}

/// The label of a tick at `v` on a bar spanning `span` pixels of disparity.
fn label(v: f32, span: f32) -> String {
    if span >= 20.0 {
        format!("{v:.0}")
    } else if span >= 2.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.2}")
    }
}

/// The legend under a map `width` wide: a margin, the turbo bar from `lo` (left) to `hi`
/// (right), tick marks, and their labels (five where they fit, else the two ends, then `px`),
/// as RGB rows. Glyphs scale with the width so that they stay readable on large maps.
pub fn legend_rows(width: usize, lo: f32, hi: f32) -> Vec<u8> {
    let s = (width / 320).clamp(1, 4);
    let margin = 6 * s;
    let (bar_h, tick_h, text_h) = (8 * s, 3 * s, 7 * s);
    let height = 2 * s + bar_h + tick_h + s + text_h + 3 * s;
    let mut img = vec![BACKGROUND; width * height];
    let x0 = margin.min(width / 4);
    let x1 = width.saturating_sub(x0 + 1).max(x0 + 1).min(width - 1);
    let top = 2 * s;
    for x in x0..=x1 {
        let c = turbo((x - x0) as f32 / (x1 - x0).max(1) as f32);
        for y in top..top + bar_h {
            img[y * width + x] = c;
        }
    }
    let char_w = 6 * s;
    let labels: Vec<(f32, String)> = {
        let five: Vec<f32> = (0..5).map(|i| lo + (hi - lo) * i as f32 / 4.0).collect();
        let all: Vec<(f32, String)> = five.iter().map(|&v| (v, label(v, hi - lo))).collect();
        let widest = all.iter().map(|(_, t)| t.len()).max().unwrap_or(1) + 1;
        if 5 * widest * char_w <= x1 - x0 {
            all
        } else {
            vec![all[0].clone(), all[4].clone()]
        }
    };
    let text_top = top + bar_h + tick_h + s;
    let n = labels.len();
    for (i, (_, text)) in labels.iter().enumerate() {
        let tick = x0 + (x1 - x0) * i / (n - 1).max(1);
        for y in top + bar_h..top + bar_h + tick_h {
            for dx in 0..s {
                if let Some(p) = img.get_mut(y * width + (tick + dx).min(width - 1)) {
                    *p = INK;
                }
            }
        }
        let text = if i == n - 1 {
            format!("{text} px")
        } else {
            text.clone()
        };
        let text_w = text.len() * char_w;
        // the ends' labels start and end with the bar, the others are centred on their ticks
        let start = match i {
            0 => x0,
            _ if i == n - 1 => (x1 + 1).saturating_sub(text_w),
            _ => tick.saturating_sub(text_w / 2),
        }
        .min(width.saturating_sub(text_w));
        draw_text(&mut img, width, start, text_top, s, &text);
    }
    img.into_iter().flatten().collect()
}

fn draw_text(img: &mut [[u8; 3]], width: usize, x: usize, y: usize, s: usize, text: &str) {
    for (k, c) in text.chars().enumerate() {
        let Some(rows) = glyph(c) else { continue };
        for (r, bits) in rows.iter().enumerate() {
            for col in 0..5 {
                if bits & (0x10 >> col) == 0 {
                    continue;
                }
                for dy in 0..s {
                    for dx in 0..s {
                        let px = x + k * 6 * s + col * s + dx;
                        let py = y + r * s + dy;
                        if px < width {
                            if let Some(p) = img.get_mut(py * width + px) {
                                *p = INK;
                            }
                        }
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_own_range_leaves_out_a_speck_and_keeps_a_ramp() {
        let mut ramp: Vec<f32> = (0..1000).map(|i| i as f32 / 10.0).collect();
        assert_eq!(own_range(&ramp), (0.5, 99.4));
        ramp[7] = 5000.0;
        ramp[8] = f32::INFINITY;
        let (lo, hi) = own_range(&ramp);
        assert!(hi < 100.0 && lo < 1.0, "{lo} {hi}");
        assert_eq!(own_range(&[f32::NAN]), (0.0, 0.0));
    }

    #[test]
    fn the_legend_is_the_bar_from_lo_to_hi_with_labels_below() {
        let width = 320;
        let rows = legend_rows(width, 0.0, 48.0);
        assert_eq!(rows.len() % (3 * width), 0);
        let height = rows.len() / (3 * width);
        let at = |x: usize, y: usize| -> [u8; 3] {
            let i = 3 * (y * width + x);
            [rows[i], rows[i + 1], rows[i + 2]]
        };
        // the bar's row: turbo from its left end to its right end
        assert_eq!(at(6, 4), turbo(0.0));
        assert_eq!(at(width - 7, 4), turbo(1.0));
        assert_eq!(at(0, 4), BACKGROUND, "the margin");
        // labels: ink in the text rows under the left end and under the middle, none far right
        let ink = |x0: usize, x1: usize| {
            (x0..x1).any(|x| (15..height).any(|y| at(x, y) == INK && y > 14))
        };
        assert!(ink(0, 20), "the 0 under the left end");
        assert!(ink(width / 2 - 8, width / 2 + 8), "the 24 under the middle");
        // a narrow map keeps the two ends only, inside its width
        let narrow = legend_rows(64, 0.0, 1.5);
        assert_eq!(narrow.len() % (3 * 64), 0);
    }

    #[test]
    fn a_view_keeps_the_maps_pixels_and_adds_the_legend_below() {
        let d = Disparity::new(
            8,
            2,
            vec![
                0.0,
                1.0,
                2.0,
                3.0,
                4.0,
                5.0,
                6.0,
                7.0,
                7.0,
                f32::INFINITY,
                3.5,
                0.0,
                0.0,
                0.0,
                0.0,
                9.0,
            ],
        );
        for legend in [false, true] {
            let v = encode_colour(&d, Some((0.0, 7.0)), legend).unwrap();
            let img = image::load_from_memory(&v.png).unwrap().to_rgb8();
            assert_eq!(img.width(), 8);
            let extra = if legend {
                legend_rows(8, 0.0, 7.0).len() / 24
            } else {
                0
            };
            assert_eq!(img.height() as usize, 2 + extra);
            assert_eq!(img.get_pixel(7, 0).0, turbo(1.0));
            assert_eq!(img.get_pixel(1, 1).0, [0, 0, 0], "unknown is black");
            assert_eq!(v.clipped, 1, "the 9 beyond 7");
            assert!(!v.own_range);
        }
    }
}
