//! The training curve: test PSNR against wall-clock training seconds, its
//! threshold crossings, and an SVG plot of several curves (e.g. one per
//! backend) with reference lines at chosen PSNRs.

use std::path::Path;

use plotters::prelude::*;
use serde::{Deserialize, Serialize};

use crate::io::{one_line, write_atomic};
use super::OutputError;

/// One evaluation during training, as the trainer records it in
/// `metrics.json` under `curve`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CurvePoint {
    /// Training wall-clock seconds so far, evaluation time excluded.
    pub seconds: f64,
    /// Optimizer steps so far.
    pub step: u64,
    /// Training loss at this step (NaN before the first step).
    #[serde(deserialize_with = "crate::io::nan_if_null")]
    pub loss: f64,
    /// Test PSNR in dB.
    #[serde(deserialize_with = "crate::io::nan_if_null")]
    pub psnr: f64,
}

/// The first time `curve` (in training order) reaches `psnr >= db`, linearly
/// interpolated between the last point below and the first at or above.
/// Points with a NaN PSNR or non-finite seconds are skipped; a crossing into
/// an infinite PSNR is reported at that point's time (nothing to interpolate).
/// `None` if the curve never reaches `db`.
pub fn crossing_seconds(curve: &[CurvePoint], db: f64) -> Option<f64> {
    let mut prev: Option<&CurvePoint> = None;
    for p in curve
        .iter()
        .filter(|p| !p.psnr.is_nan() && p.seconds.is_finite())
    {
        if p.psnr >= db {
            return Some(match prev {
                Some(q) if p.psnr.is_finite() && q.psnr.is_finite() => {
                    let t = (db - q.psnr) / (p.psnr - q.psnr);
                    q.seconds + t * (p.seconds - q.seconds)
                }
                _ => p.seconds,
            });
        }
        prev = Some(p);
    }
    None
}

const SIZE: (u32, u32) = (960, 600);
const X_LABEL: &str = "training seconds (wall clock, evaluation excluded)";
const Y_LABEL: &str = "test PSNR (dB)";

/// Plots test PSNR (dB) against training seconds as an SVG: one line (with a
/// dot per evaluation) per named series, and a dashed grey horizontal line at
/// each of `marks_db`. Points with a non-finite time or PSNR are skipped. With
/// no plottable point at all the file is still written: empty axes (and the
/// marks) under the title suffixed "(no data)". Written atomically.
pub fn plot_psnr_curve(
    path: &Path,
    title: &str,
    series: &[(String, Vec<CurvePoint>)],
    marks_db: &[f64],
) -> Result<(), OutputError> {
    let lines: Vec<(&str, Vec<(f64, f64)>)> = series
        .iter()
        .map(|(name, curve)| {
            let pts = curve
                .iter()
                .filter(|p| p.seconds.is_finite() && p.psnr.is_finite())
                .map(|p| (p.seconds, p.psnr))
                .collect();
            (name.as_str(), pts)
        })
        .collect();
    let marks: Vec<f64> = marks_db.iter().copied().filter(|m| m.is_finite()).collect();
    let all = || lines.iter().flat_map(|(_, pts)| pts.iter());
    let no_data = all().next().is_none();

    let x_max = all().map(|p| p.0).fold(0.0_f64, f64::max);
    let x_range = 0.0_f64.min(all().map(|p| p.0).fold(0.0, f64::min))..if x_max > 0.0 {
        x_max * 1.02
    } else {
        1.0
    };
    let ys = || all().map(|p| p.1).chain(marks.iter().copied());
    let (y_lo, y_hi) = match (ys().reduce(f64::min), ys().reduce(f64::max)) {
        (Some(lo), Some(hi)) => ((lo - 1.0).floor(), (hi + 1.0).ceil()),
        _ => (0.0, 40.0),
    };
    let caption = if no_data {
        format!("{title} (no data)")
    } else {
        title.to_string()
    };

    let mut svg = String::new();
    draw(&mut svg, &caption, &lines, &marks, x_range, y_lo..y_hi).map_err(|msg| {
        OutputError::Encode {
            path: path.to_path_buf(),
            msg,
        }
    })?;
    Ok(write_atomic(path, svg.as_bytes())?)
}

type Lines<'a> = [(&'a str, Vec<(f64, f64)>)];

fn draw(
    svg: &mut String,
    caption: &str,
    lines: &Lines<'_>,
    marks: &[f64],
    x: std::ops::Range<f64>,
    y: std::ops::Range<f64>,
) -> Result<(), String> {
    let root = SVGBackend::with_string(svg, SIZE).into_drawing_area();
    let e = |e: DrawingAreaErrorKind<_>| one_line(e);
    root.fill(&WHITE).map_err(e)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(caption, ("sans-serif", 22))
        .margin(16)
        .x_label_area_size(48)
        .y_label_area_size(60)
        .build_cartesian_2d(x.clone(), y)
        .map_err(e)?;
    chart
        .configure_mesh()
        .x_desc(X_LABEL)
        .y_desc(Y_LABEL)
        .draw()
        .map_err(e)?;
    for &db in marks {
        let style = ShapeStyle::from(&RGBColor(128, 128, 128)).stroke_width(1);
        chart
            .draw_series(DashedLineSeries::new(
                [(x.start, db), (x.end, db)],
                8,
                6,
                style,
            ))
            .map_err(e)?;
    }
    for (i, (name, pts)) in lines.iter().enumerate() {
        let color = Palette99::pick(i).to_rgba();
        chart
            .draw_series(LineSeries::new(pts.iter().copied(), color.stroke_width(2)))
            .map_err(e)?
            .label(*name)
            .legend(move |(lx, ly)| {
                PathElement::new([(lx, ly), (lx + 20, ly)], color.stroke_width(2))
            });
        chart
            .draw_series(pts.iter().map(|&p| Circle::new(p, 3, color.filled())))
            .map_err(e)?;
    }
    if !lines.is_empty() {
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerRight)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(e)?;
    }
    root.present().map_err(e)
}
