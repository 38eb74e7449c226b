//! The report's SVGs: PSNR against training seconds (one line per backend,
//! or per setting: `yamata_nerf::eval::plot_psnr_curve`), and the render
//! trade-off as labelled points (ms per frame against PSNR), the front
//! joined by a line.

use std::path::Path;

use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use yamata_nerf::eval::{self, CurvePoint};
use yamata_nerf::run::CURVE_MARKS_DB;

use crate::BenchError;

fn file_error(path: &Path, msg: impl std::fmt::Display) -> BenchError {
    BenchError::File { path: path.to_path_buf(), msg: msg.to_string() }
}

/// One line per named curve, with the 20 / 25 / 28 dB marks.
pub fn curves(path: &Path, title: &str, series: &[(String, Vec<CurvePoint>)]) -> Result<(), BenchError> {
    eval::plot_psnr_curve(path, title, series, &CURVE_MARKS_DB).map_err(|e| file_error(path, e))
}

/// Labelled points (x: ms per frame, y: PSNR); the points flagged on the
/// front are joined in x order.
pub fn scatter(path: &Path, title: &str, points: &[(String, f64, f64, bool)]) -> Result<(), BenchError> {
    let mut svg = String::new();
    draw_scatter(&mut svg, title, points).map_err(|m| file_error(path, m))?;
    yamata_nerf::io::write_atomic(path, svg.as_bytes()).map_err(|e| file_error(path, e))
}

fn range(values: impl Iterator<Item = f64> + Clone, pad: f64) -> std::ops::Range<f64> {
    let lo = values.clone().fold(f64::INFINITY, f64::min);
    let hi = values.fold(f64::NEG_INFINITY, f64::max);
    if !lo.is_finite() || !hi.is_finite() {
        return 0.0..1.0;
    }
    let span = (hi - lo).max(1e-9);
    (lo - pad * span).min(lo - 1e-3)..(hi + pad * span).max(hi + 1e-3)
}

fn draw_scatter(svg: &mut String, title: &str, points: &[(String, f64, f64, bool)]) -> Result<(), String> {
    let finite: Vec<_> = points.iter().filter(|p| p.1.is_finite() && p.2.is_finite()).collect();
    let x = range(finite.iter().map(|p| p.1), 0.15);
    let y = range(finite.iter().map(|p| p.2), 0.15);
    let (x_mid, x_span, y_span) = (0.5 * (x.start + x.end), x.end - x.start, y.end - y.start);
    let root = SVGBackend::with_string(svg, (900, 560)).into_drawing_area();
    let e = |e: DrawingAreaErrorKind<_>| e.to_string().replace('\n', " ");
    root.fill(&WHITE).map_err(e)?;
    let caption = if finite.is_empty() { format!("{title} (no data)") } else { title.to_string() };
    let mut chart = ChartBuilder::on(&root)
        .caption(caption, ("sans-serif", 22))
        .margin(16)
        .x_label_area_size(48)
        .y_label_area_size(60)
        .build_cartesian_2d(x, y)
        .map_err(e)?;
    chart.configure_mesh().x_desc("render ms per frame").y_desc("test PSNR (dB)").draw().map_err(e)?;
    let mut front: Vec<(f64, f64)> = finite.iter().filter(|p| p.3).map(|p| (p.1, p.2)).collect();
    front.sort_by(|a, b| a.0.total_cmp(&b.0));
    let blue = RGBColor(31, 119, 180);
    chart.draw_series(LineSeries::new(front, blue.stroke_width(2))).map_err(e)?;
    // Labels beside their point, on the side towards the middle (so none
    // runs off the plot), and moved down a line while they would overlap a
    // label already drawn near the same point.
    let mut placed: Vec<(f64, f64, i32)> = Vec::new();
    for p in &finite {
        let color = if p.3 { blue } else { RGBColor(128, 128, 128) };
        let near = |q: &(f64, f64, i32), dy: i32| (q.0 - p.1).abs() < 0.08 * x_span && (q.1 - p.2).abs() < 0.05 * y_span && q.2 == dy;
        let mut dy = 2;
        while placed.iter().any(|q| near(q, dy)) {
            dy += 15;
        }
        placed.push((p.1, p.2, dy));
        let left = p.1 > x_mid;
        let style = TextStyle::from(("sans-serif", 13).into_font()).pos(Pos::new(if left { HPos::Right } else { HPos::Left }, VPos::Top));
        let label = EmptyElement::at((p.1, p.2)) + Circle::new((0, 0), 4, color.filled()) + Text::new(p.0.clone(), (if left { -7 } else { 7 }, dy), style);
        chart.draw_series(std::iter::once(label)).map_err(e)?;
    }
    root.present().map_err(e)
}
