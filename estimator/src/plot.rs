//! PNG figures of evaluation traces, drawn with `plotters`' bitmap backend: estimated vs true
//! roll, pitch and yaw of one flight (like thesis Figs. 4.9, 4.11, 4.12) and estimated vs
//! true gyro bias (like Fig. 4.10).
//!
//! The figures are rendered in memory and returned as PNG bytes (the library does no IO; the
//! caller writes the file). Text (titles, tick labels, the legend) is drawn with a small
//! built-in 5 × 7 pixel font, so no system font or font library is needed; it prints
//! letters in upper case.
//!
//! ```
//! use estimator::flights::{self, Flight};
//! use estimator::sensors::SensorProfile;
//! # use estimator::filter::{AttitudeFilter, FilterStatus, ImuSample};
//! # use nalgebra::UnitQuaternion;
//! # struct Level;
//! # impl AttitudeFilter for Level {
//! #     fn name(&self) -> &'static str { "level" }
//! #     fn update_imu(&mut self, _: &ImuSample) {}
//! #     fn attitude(&self) -> UnitQuaternion<f64> { UnitQuaternion::identity() }
//! #     fn status(&self) -> FilterStatus { FilterStatus::default() }
//! #     fn reset(&mut self) {}
//! # }
//! let data = flights::generate(Flight::Two, 1, &SensorProfile::thesis()).unwrap();
//! let (_, trace) = flights::evaluate_with(&data, &mut Level, &Default::default());
//! let png = estimator::plot::attitude_png("FLIGHT 2", &[trace]).unwrap();
//! assert_eq!(&png[1..4], b"PNG");
//! ```

use plotters::prelude::*;

use crate::flights::Trace;

/// Errors of figure drawing.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// Nothing to draw.
    #[error("no trace to plot")]
    Empty,
    /// The traces are not of the same flight and length.
    #[error("traces differ: {0}")]
    Mismatch(String),
    /// The drawing backend failed.
    #[error("drawing failed: {0}")]
    Draw(String),
    /// PNG encoding failed.
    #[error("PNG encoding failed: {0}")]
    Encode(String),
}

/// Width of a figure, pixels.
pub const WIDTH_PX: u32 = 1200;
/// Height of a figure, pixels.
pub const HEIGHT_PX: u32 = 960;

const PALETTE: [RGBColor; 6] = [
    RGBColor(220, 40, 40),
    RGBColor(30, 90, 220),
    RGBColor(20, 150, 50),
    RGBColor(230, 140, 0),
    RGBColor(150, 50, 180),
    RGBColor(0, 160, 170),
];

/// Estimated vs true roll, pitch and yaw (degrees) over time: three panels, the truth in
/// black and one colour per trace, a legend naming the filters. All traces must come from
/// the same flight (the truth is taken from the first).
///
/// # Errors
/// [`PlotError::Empty`] for no traces, [`PlotError::Mismatch`] for traces of different
/// lengths, [`PlotError::Draw`] / [`PlotError::Encode`] if rendering fails.
pub fn attitude_png(title: &str, traces: &[Trace]) -> Result<Vec<u8>, PlotError> {
    let first = check(traces)?;
    let panels = ["ROLL (DEG)", "PITCH (DEG)", "YAW (DEG)"].map(|label| Panel {
        label,
        truth: Vec::new(),
        series: Vec::new(),
        wraps: !label.starts_with("PITCH"),
    });
    let mut panels = panels;
    for (i, panel) in panels.iter_mut().enumerate() {
        panel.truth = first.true_deg.iter().map(|v| v[i]).collect();
        panel.series = traces
            .iter()
            .map(|t| t.est_deg.iter().map(|v| v[i]).collect())
            .collect();
    }
    render(title, &first.t_s, traces, &panels)
}

/// Estimated vs true gyro bias (°/s) over time, one panel per axis (p, q, r).
///
/// # Errors
/// As [`attitude_png`].
pub fn gyro_bias_png(title: &str, traces: &[Trace]) -> Result<Vec<u8>, PlotError> {
    let first = check(traces)?;
    let mut panels = ["P BIAS (DEG/S)", "Q BIAS (DEG/S)", "R BIAS (DEG/S)"].map(|label| Panel {
        label,
        truth: Vec::new(),
        series: Vec::new(),
        wraps: false,
    });
    for (i, panel) in panels.iter_mut().enumerate() {
        panel.truth = first.true_bias_dps.iter().map(|v| v[i]).collect();
        panel.series = traces
            .iter()
            .map(|t| t.est_bias_dps.iter().map(|v| v[i]).collect())
            .collect();
    }
    render(title, &first.t_s, traces, &panels)
}

struct Panel {
    label: &'static str,
    truth: Vec<f64>,
    series: Vec<Vec<f64>>,
    /// Angles that wrap at ±180° (roll, yaw): lines are broken at the jump.
    wraps: bool,
}

fn check(traces: &[Trace]) -> Result<&Trace, PlotError> {
    let first = traces.first().ok_or(PlotError::Empty)?;
    if first.t_s.is_empty() {
        return Err(PlotError::Empty);
    }
    for t in traces {
        if t.t_s.len() != first.t_s.len() || t.flight != first.flight {
            return Err(PlotError::Mismatch(format!(
                "{} on flight {} has {} samples, {} on flight {} has {}",
                t.filter,
                t.flight,
                t.t_s.len(),
                first.filter,
                first.flight,
                first.t_s.len()
            )));
        }
    }
    Ok(first)
}

fn draw_err<E: std::fmt::Debug>(e: E) -> PlotError {
    PlotError::Draw(format!("{e:?}"))
}

fn render(
    title: &str,
    t_s: &[f64],
    traces: &[Trace],
    panels: &[Panel],
) -> Result<Vec<u8>, PlotError> {
    let (w, h) = (WIDTH_PX, HEIGHT_PX);
    let mut rgb = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(draw_err)?;
        let black = RGBColor(0, 0, 0);
        text(&root, title, 80, 12, 3, &black)?;
        let (x0, x1) = (90i32, w as i32 - 30);
        let top = 50i32;
        let panel_h = (h as i32 - top - 40) / panels.len() as i32;
        let t_min = t_s[0];
        let t_max = t_s[t_s.len() - 1].max(t_min + 1e-9);
        for (pi, panel) in panels.iter().enumerate() {
            let y0 = top + pi as i32 * panel_h + 22;
            let y1 = top + (pi as i32 + 1) * panel_h - 28;
            let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
            for v in panel.truth.iter().chain(panel.series.iter().flatten()) {
                if v.is_finite() {
                    lo = lo.min(*v);
                    hi = hi.max(*v);
                }
            }
            if !lo.is_finite() {
                (lo, hi) = (-1.0, 1.0);
            }
            let pad = ((hi - lo) * 0.08).max(0.5);
            let (lo, hi) = (lo - pad, hi + pad);
            let ticks = nice_ticks(lo, hi);
            let (lo, hi) = (
                lo.min(*ticks.first().unwrap_or(&lo)),
                hi.max(*ticks.last().unwrap_or(&hi)),
            );
            let px = |t: f64| x0 + ((t - t_min) / (t_max - t_min) * f64::from(x1 - x0)) as i32;
            let py = |v: f64| y1 - ((v - lo) / (hi - lo) * f64::from(y1 - y0)) as i32;
            let grey = RGBColor(215, 215, 215);
            for &v in &ticks {
                root.draw(&PathElement::new(vec![(x0, py(v)), (x1, py(v))], grey))
                    .map_err(draw_err)?;
                let label = format_tick(v, &ticks);
                let lw = text_width(&label, 2);
                text(&root, &label, x0 - 8 - lw, py(v) - 7, 2, &black)?;
            }
            for v in nice_ticks(t_min, t_max) {
                if v < t_min || v > t_max {
                    continue;
                }
                root.draw(&PathElement::new(vec![(px(v), y0), (px(v), y1)], grey))
                    .map_err(draw_err)?;
                let label = format_tick(v, &nice_ticks(t_min, t_max));
                text(
                    &root,
                    &label,
                    px(v) - text_width(&label, 2) / 2,
                    y1 + 6,
                    2,
                    &black,
                )?;
            }
            root.draw(&Rectangle::new([(x0, y0), (x1, y1)], black))
                .map_err(draw_err)?;
            text(&root, panel.label, x0, y0 - 20, 2, &black)?;
            if pi == panels.len() - 1 {
                text(
                    &root,
                    "T (S)",
                    x1 - text_width("T (S)", 2),
                    y1 + 24,
                    2,
                    &black,
                )?;
            }
            let mut lines: Vec<(&[f64], RGBColor, u32)> = vec![(&panel.truth, black, 3)];
            for (si, s) in panel.series.iter().enumerate() {
                lines.push((s, PALETTE[si % PALETTE.len()], 2));
            }
            for (values, color, width) in lines {
                for run in runs(t_s, values, panel.wraps) {
                    let pts: Vec<(i32, i32)> = run.iter().map(|&(t, v)| (px(t), py(v))).collect();
                    root.draw(&PathElement::new(pts, color.stroke_width(width)))
                        .map_err(draw_err)?;
                }
            }
            if pi == 0 {
                // Legend, top right of the first panel.
                let mut names: Vec<(String, RGBColor)> = vec![("TRUE".to_owned(), black)];
                for (si, t) in traces.iter().enumerate() {
                    names.push((t.filter.clone(), PALETTE[si % PALETTE.len()]));
                }
                let lw = names
                    .iter()
                    .map(|(n, _)| text_width(n, 2))
                    .max()
                    .unwrap_or(0)
                    + 50;
                let lx = x1 - lw - 10;
                let ly = y0 + 8;
                let lh = names.len() as i32 * 20 + 8;
                root.draw(&Rectangle::new(
                    [(lx, ly), (lx + lw, ly + lh)],
                    WHITE.filled(),
                ))
                .map_err(draw_err)?;
                root.draw(&Rectangle::new([(lx, ly), (lx + lw, ly + lh)], black))
                    .map_err(draw_err)?;
                for (ni, (name, color)) in names.iter().enumerate() {
                    let yy = ly + 12 + ni as i32 * 20;
                    root.draw(&PathElement::new(
                        vec![(lx + 8, yy), (lx + 38, yy)],
                        color.stroke_width(3),
                    ))
                    .map_err(draw_err)?;
                    text(&root, name, lx + 46, yy - 7, 2, &black)?;
                }
            }
        }
        root.present().map_err(draw_err)?;
    }
    encode_png(&rgb, w, h)
}

/// Contiguous runs of finite points; for wrapping angles a jump of more than 180° starts a
/// new run.
fn runs(t_s: &[f64], values: &[f64], wraps: bool) -> Vec<Vec<(f64, f64)>> {
    let mut out: Vec<Vec<(f64, f64)>> = vec![];
    let mut cur: Vec<(f64, f64)> = vec![];
    for (&t, &v) in t_s.iter().zip(values) {
        if !v.is_finite() {
            if cur.len() > 1 {
                out.push(std::mem::take(&mut cur));
            }
            cur.clear();
            continue;
        }
        if wraps && cur.last().is_some_and(|&(_, p)| (v - p).abs() > 180.0) {
            out.push(std::mem::take(&mut cur));
        }
        cur.push((t, v));
    }
    if cur.len() > 1 {
        out.push(cur);
    }
    out
}

/// Round tick values covering `[lo, hi]`: steps of 1, 2 or 5 times a power of ten, about
/// five of them.
fn nice_ticks(lo: f64, hi: f64) -> Vec<f64> {
    let span = (hi - lo).max(1e-9);
    let mag = 10f64.powf((span / 6.0).log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0, 20.0]
        .into_iter()
        .map(|m| m * mag)
        .min_by(|a, b| {
            let da = (span / a - 6.0).abs();
            let db = (span / b - 6.0).abs();
            da.total_cmp(&db)
        })
        .unwrap_or(mag);
    let start = (lo / step).ceil() as i64;
    let end = (hi / step).floor() as i64;
    (start..=end)
        .map(|k| (k as f64 * step * 1e9).round() / 1e9)
        .collect()
}

fn format_tick(v: f64, ticks: &[f64]) -> String {
    let step = if ticks.len() > 1 {
        ticks[1] - ticks[0]
    } else {
        1.0
    };
    let decimals = if step >= 1.0 {
        0
    } else {
        (-step.log10().floor()) as usize
    };
    let s = format!("{v:.decimals$}");
    // "-0" reads badly.
    if s.trim_start_matches('-')
        .chars()
        .all(|c| c == '0' || c == '.')
    {
        s.trim_start_matches('-').to_owned()
    } else {
        s
    }
}

fn encode_png(rgb: &[u8], w: u32, h: u32) -> Result<Vec<u8>, PlotError> {
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, w, h);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut writer = enc
            .write_header()
            .map_err(|e| PlotError::Encode(e.to_string()))?;
        writer
            .write_image_data(rgb)
            .map_err(|e| PlotError::Encode(e.to_string()))?;
        writer
            .finish()
            .map_err(|e| PlotError::Encode(e.to_string()))?;
    }
    Ok(out)
}

/// Width in pixels of `s` in the built-in font at `scale`.
fn text_width(s: &str, scale: i32) -> i32 {
    s.chars().count() as i32 * 6 * scale
}

/// Draws `s` with its top-left corner at `(x, y)`, each font pixel a `scale`² square.
fn text<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    s: &str,
    x: i32,
    y: i32,
    scale: i32,
    color: &RGBColor,
) -> Result<(), PlotError> {
    for (ci, ch) in s.chars().enumerate() {
        let rows = glyph(ch);
        let cx = x + ci as i32 * 6 * scale;
        for (ry, row) in rows.iter().enumerate() {
            for bit in 0..5 {
                if row & (0b10000 >> bit) != 0 {
                    let px = cx + bit * scale;
                    let py = y + ry as i32 * scale;
                    area.draw(&Rectangle::new(
                        [(px, py), (px + scale - 1, py + scale - 1)],
                        color.filled(),
                    ))
                    .map_err(draw_err)?;
                }
            }
        }
    }
    Ok(())
}

/// The 5 × 7 glyph of a character (rows top to bottom, bit 4 leftmost). Lower case prints as
/// upper case; anything unknown as a hollow box.
fn glyph(c: char) -> [u8; 7] {
    match c.to_ascii_uppercase() {
        '0' => [0x0E, 0x11, 0x13, 0x15, 0x19, 0x11, 0x0E],
        '1' => [0x04, 0x0C, 0x04, 0x04, 0x04, 0x04, 0x0E],
        '2' => [0x0E, 0x11, 0x01, 0x02, 0x04, 0x08, 0x1F],
        '3' => [0x1F, 0x02, 0x04, 0x02, 0x01, 0x11, 0x0E],
        '4' => [0x02, 0x06, 0x0A, 0x12, 0x1F, 0x02, 0x02],
        '5' => [0x1F, 0x10, 0x1E, 0x01, 0x01, 0x11, 0x0E],
        '6' => [0x06, 0x08, 0x10, 0x1E, 0x11, 0x11, 0x0E],
        '7' => [0x1F, 0x01, 0x02, 0x04, 0x08, 0x08, 0x08],
        '8' => [0x0E, 0x11, 0x11, 0x0E, 0x11, 0x11, 0x0E],
        '9' => [0x0E, 0x11, 0x11, 0x0F, 0x01, 0x02, 0x0C],
        'A' => [0x0E, 0x11, 0x11, 0x1F, 0x11, 0x11, 0x11],
        'B' => [0x1E, 0x11, 0x11, 0x1E, 0x11, 0x11, 0x1E],
        'C' => [0x0E, 0x11, 0x10, 0x10, 0x10, 0x11, 0x0E],
        'D' => [0x1C, 0x12, 0x11, 0x11, 0x11, 0x12, 0x1C],
        'E' => [0x1F, 0x10, 0x10, 0x1E, 0x10, 0x10, 0x1F],
        'F' => [0x1F, 0x10, 0x10, 0x1E, 0x10, 0x10, 0x10],
        'G' => [0x0E, 0x11, 0x10, 0x17, 0x11, 0x11, 0x0F],
        'H' => [0x11, 0x11, 0x11, 0x1F, 0x11, 0x11, 0x11],
        'I' => [0x0E, 0x04, 0x04, 0x04, 0x04, 0x04, 0x0E],
        'J' => [0x07, 0x02, 0x02, 0x02, 0x02, 0x12, 0x0C],
        'K' => [0x11, 0x12, 0x14, 0x18, 0x14, 0x12, 0x11],
        'L' => [0x10, 0x10, 0x10, 0x10, 0x10, 0x10, 0x1F],
        'M' => [0x11, 0x1B, 0x15, 0x15, 0x11, 0x11, 0x11],
        'N' => [0x11, 0x11, 0x19, 0x15, 0x13, 0x11, 0x11],
        'O' => [0x0E, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0E],
        'P' => [0x1E, 0x11, 0x11, 0x1E, 0x10, 0x10, 0x10],
        'Q' => [0x0E, 0x11, 0x11, 0x11, 0x15, 0x12, 0x0D],
        'R' => [0x1E, 0x11, 0x11, 0x1E, 0x14, 0x12, 0x11],
        'S' => [0x0F, 0x10, 0x10, 0x0E, 0x01, 0x01, 0x1E],
        'T' => [0x1F, 0x04, 0x04, 0x04, 0x04, 0x04, 0x04],
        'U' => [0x11, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0E],
        'V' => [0x11, 0x11, 0x11, 0x11, 0x11, 0x0A, 0x04],
        'W' => [0x11, 0x11, 0x11, 0x15, 0x15, 0x15, 0x0A],
        'X' => [0x11, 0x11, 0x0A, 0x04, 0x0A, 0x11, 0x11],
        'Y' => [0x11, 0x11, 0x11, 0x0A, 0x04, 0x04, 0x04],
        'Z' => [0x1F, 0x01, 0x02, 0x04, 0x08, 0x10, 0x1F],
        '-' => [0x00, 0x00, 0x00, 0x1F, 0x00, 0x00, 0x00],
        '.' => [0x00, 0x00, 0x00, 0x00, 0x00, 0x0C, 0x0C],
        ',' => [0x00, 0x00, 0x00, 0x00, 0x0C, 0x04, 0x08],
        '+' => [0x00, 0x04, 0x04, 0x1F, 0x04, 0x04, 0x00],
        '/' => [0x01, 0x02, 0x02, 0x04, 0x08, 0x08, 0x10],
        ':' => [0x00, 0x0C, 0x0C, 0x00, 0x0C, 0x0C, 0x00],
        '(' => [0x02, 0x04, 0x08, 0x08, 0x08, 0x04, 0x02],
        ')' => [0x08, 0x04, 0x02, 0x02, 0x02, 0x04, 0x08],
        '=' => [0x00, 0x00, 0x1F, 0x00, 0x1F, 0x00, 0x00],
        '_' => [0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x1F],
        '°' => [0x0C, 0x12, 0x12, 0x0C, 0x00, 0x00, 0x00],
        ' ' => [0x00; 7],
        _ => [0x1F, 0x11, 0x11, 0x11, 0x11, 0x11, 0x1F],
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::flights::Flight;

    fn trace(name: &str, n: usize, offset: f64) -> Trace {
        let t_s: Vec<f64> = (0..n).map(|k| k as f64 * 0.02).collect();
        let truth: Vec<[f64; 3]> = t_s
            .iter()
            .map(|t| [10.0 * (t * 0.5).sin(), 5.0, (t * 10.0) % 360.0 - 180.0])
            .collect();
        Trace {
            filter: name.to_owned(),
            flight: Flight::One,
            est_deg: truth.iter().map(|v| v.map(|x| x + offset)).collect(),
            true_deg: truth,
            true_bias_dps: vec![[-2.8, 4.3, -0.7]; n],
            est_bias_dps: t_s
                .iter()
                .map(|t| [-2.8 * (1.0 - (-t).exp()), 0.0, 0.0])
                .collect(),
            t_s,
        }
    }

    fn decode(png_bytes: &[u8]) -> (u32, u32, Vec<u8>) {
        let dec = png::Decoder::new(std::io::Cursor::new(png_bytes));
        let mut reader = dec.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size()];
        let info = reader.next_frame(&mut buf).unwrap();
        buf.truncate(info.buffer_size());
        (info.width, info.height, buf)
    }

    #[test]
    fn attitude_figure_is_a_png_with_every_colour() {
        let png = attitude_png(
            "FLIGHT 1",
            &[trace("NLCF", 3000, 1.0), trace("mEKF-7s", 3000, -1.0)],
        )
        .unwrap();
        let (w, h, rgb) = decode(&png);
        assert_eq!((w, h), (WIDTH_PX, HEIGHT_PX));
        let count = |c: RGBColor| {
            rgb.chunks(3)
                .filter(|p| p[0] == c.0 && p[1] == c.1 && p[2] == c.2)
                .count()
        };
        assert!(count(PALETTE[0]) > 1000, "first filter drawn");
        assert!(count(PALETTE[1]) > 1000, "second filter drawn");
        assert!(count(RGBColor(0, 0, 0)) > 5000, "truth, frames and text");
        assert!(count(PALETTE[2]) == 0, "no third filter");
    }

    #[test]
    fn bias_figure_draws_and_bad_input_is_an_error() {
        let png = gyro_bias_png("FLIGHT 1 GYRO BIAS", &[trace("EKF-7s", 500, 0.0)]).unwrap();
        assert_eq!(&png[1..4], b"PNG");
        assert!(matches!(attitude_png("x", &[]), Err(PlotError::Empty)));
        assert!(matches!(
            attitude_png("x", &[trace("a", 10, 0.0), trace("b", 11, 0.0)]),
            Err(PlotError::Mismatch(_))
        ));
    }

    #[test]
    fn ticks_are_round_and_wrapping_lines_break() {
        assert_eq!(
            nice_ticks(0.0, 60.0),
            vec![0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0]
        );
        assert_eq!(
            nice_ticks(-0.93, 0.4),
            vec![-0.8, -0.6, -0.4, -0.2, 0.0, 0.2, 0.4]
        );
        assert_eq!(format_tick(-0.0, &[-0.2, 0.0]), "0.0");
        let r = runs(&[0.0, 1.0, 2.0, 3.0], &[170.0, 179.0, -179.0, -170.0], true);
        assert_eq!(r.len(), 2);
        let r = runs(&[0.0, 1.0, 2.0], &[1.0, f64::NAN, 2.0], false);
        assert!(r.is_empty());
    }
}
