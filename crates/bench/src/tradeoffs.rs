//! Run time against error on one backend (the fastest end to end): each
//! setting that trades one for the other, changed alone from the default,
//! trained for the same short budget; and the render-time settings on the
//! default run's field. The skipping section reads its rows from here
//! (occupancy grid and early termination on and off).

use std::path::Path;
use std::sync::Arc;

use serde::{Deserialize, Serialize};
use yamata::Device;
use yamata_nerf::eval::CurvePoint;
use yamata_nerf::model::hash_grid::TablePrecision;
use yamata_nerf::model::network::NetworkConfig;
use yamata_nerf::train::TrainSettings;

use crate::runs::{self, RenderSettings, Rendering, RunSpec, Trained};
use crate::{BenchError, Plan, Progress};

/// One training setting.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TrainingRow {
    pub setting: String,
    pub is_default: bool,
    /// `None`: not run (`error` says why).
    pub run: Option<Trained>,
    /// At some point of its curve no other setting had reached a higher
    /// test PSNR by the same training second: the best choice for some
    /// time budget (the upper envelope of the trade-off plot).
    pub pareto: bool,
    pub error: Option<String>,
}

/// One render-time setting (on the default run's field).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct RenderRow {
    pub setting: String,
    pub is_default: bool,
    pub rendering: Option<Rendering>,
    pub pareto: bool,
    pub error: Option<String>,
}

/// How a setting changes the defaults.
type Change = Box<dyn Fn(&mut TrainSettings, &mut NetworkConfig)>;

/// A training setting: its label and how it changes the defaults, or why
/// it cannot run in this build (the row says so).
struct Setting {
    label: String,
    change: Result<Change, String>,
}

fn setting(label: String, change: impl Fn(&mut TrainSettings, &mut NetworkConfig) + 'static) -> Setting {
    Setting { label, change: Ok(Box::new(change)) }
}

/// The labels of the skipping section's four training rows.
pub const DEFAULT: &str = "default";
pub const NO_OCCUPANCY: &str = "no occupancy grid";
pub const NO_EARLY_STOP: &str = "no early termination / occlusion truncation";
pub const UNIFORM: &str = "uniform marching (neither)";

/// Every setting; `quick` keeps one direction of each pair (the cheaper).
fn settings(defaults: &TrainSettings, network: &NetworkConfig, quick: bool) -> Vec<Setting> {
    let spd = defaults.steps_per_diagonal;
    let batch = defaults.batch_samples;
    let t = network.encoding.log2_hashmap_size;
    let lr = defaults.adam.learning_rate;
    let mut all = vec![
        setting(DEFAULT.into(), |_, _| {}),
        setting(format!("march steps per diagonal {}", spd / 2.0), move |s, _| s.steps_per_diagonal = spd / 2.0),
        setting(format!("march steps per diagonal {}", spd * 2.0), move |s, _| s.steps_per_diagonal = spd * 2.0),
        setting(format!("samples per step {}", batch / 2), move |s, _| s.batch_samples = batch / 2),
        setting(format!("samples per step {}", batch * 2), move |s, _| s.batch_samples = batch * 2),
        setting(format!("learning rate {}", lr / 2.0), move |s, _| s.adam.learning_rate = lr / 2.0),
        setting(format!("learning rate {}", lr * 2.0), move |s, _| s.adam.learning_rate = lr * 2.0),
        setting(format!("hash table 2^{}", t - 2), move |_, n| n.encoding.log2_hashmap_size = t - 2),
        setting(format!("hash table 2^{}", t + 2), move |_, n| n.encoding.log2_hashmap_size = t + 2),
        setting(NO_OCCUPANCY.into(), |s, _| s.occupancy = None),
        setting(NO_EARLY_STOP.into(), |s, _| s.early_stop = false),
        setting(UNIFORM.into(), |s, _| {
            s.occupancy = None;
            s.early_stop = false;
        }),
        // The default's samples (uniform steps on a bounded scene), marched
        // cell by cell: what the occupancy grid's mip levels save.
        setting("march cell by cell (no mip skip)".into(), |s, _| {
            if let Some(o) = s.occupancy.as_mut() {
                o.mip_skip = false;
            }
        }),
        // The same bits (tests/tests/train_deterministic.rs), the second
        // march's samples encoded again instead of copied from the
        // occlusion pass: what the reuse saves.
        setting("occlusion pass encodes again (no encoding reuse)".into(), |s, _| s.reuse_encodings = false),
        setting("f16 hash table".into(), |_, n| n.encoding.table_precision = TablePrecision::F16),
        setting("f16 MLP weights".into(), |_, n| {
            n.density.weight_precision = TablePrecision::F16;
            n.color.weight_precision = TablePrecision::F16;
        }),
    ];
    if quick {
        let dearer = [
            format!("march steps per diagonal {}", spd * 2.0),
            format!("samples per step {}", batch * 2),
            format!("hash table 2^{}", t + 2),
            // Not dearer, but one of the pair is enough for a smoke run.
            format!("learning rate {}", lr * 2.0),
        ];
        all.retain(|s| !dearer.contains(&s.label));
    }
    all
}

/// The render-time settings.
fn render_settings(plan: &Plan) -> Vec<(String, RenderSettings)> {
    let d = RenderSettings::DEFAULT;
    let mut v = vec![
        (DEFAULT.to_string(), d),
        ("march step x2 (half the samples)".into(), RenderSettings { step_scale: 2.0, ..d }),
        ("march step x0.5".into(), RenderSettings { step_scale: 0.5, ..d }),
        (NO_OCCUPANCY.into(), RenderSettings { occupancy: false, ..d }),
        (NO_EARLY_STOP.into(), RenderSettings { early_stop: false, ..d }),
        (UNIFORM.into(), RenderSettings { occupancy: false, early_stop: false, ..d }),
    ];
    if plan.quick {
        v.retain(|(label, _)| label != "march step x0.5");
    }
    v
}

pub fn run(device: &Arc<dyn Device>, plan: &Plan, data: &Path, out: &Path, progress: &mut Progress) -> (Vec<TrainingRow>, Vec<RenderRow>) {
    let (defaults, network) = runs::defaults(device.as_ref());
    let all = settings(&defaults, &network, plan.quick);
    let mut training = Vec::new();
    let mut default_dir = None;
    for (i, s) in all.iter().enumerate() {
        progress.stage(&format!("trade-offs: {} for {} s", s.label, plan.sweep_seconds), i as f64 / all.len() as f64);
        let dir = out.join("tradeoffs").join(format!("{i:02}"));
        let mut row = TrainingRow { setting: s.label.clone(), is_default: s.label == DEFAULT, run: None, pareto: false, error: None };
        match &s.change {
            Err(why) => row.error = Some(why.clone()),
            Ok(change) => {
                let (mut settings, mut net) = (defaults.clone(), network.clone());
                change(&mut settings, &mut net);
                let spec = RunSpec {
                    data,
                    out: dir.clone(),
                    seconds: plan.sweep_seconds,
                    eval_views: plan.eval_views,
                    curve_points: plan.curve_points,
                    curve_rays: plan.curve_rays,
                };
                match runs::train(device, &spec, settings, net) {
                    Ok(m) => {
                        row.run = Some(Trained::from_metrics(&m));
                        if row.is_default {
                            default_dir = Some(dir);
                        }
                    }
                    Err(e) => row.error = Some(e.to_string()),
                }
            }
        }
        training.push(row);
    }
    mark_training_front(&mut training);
    let rendering = match default_dir {
        Some(dir) => render_rows(device, plan, data, &dir, progress),
        None => vec![RenderRow {
            setting: DEFAULT.into(),
            is_default: true,
            rendering: None,
            pareto: false,
            error: Some("the default training run failed: nothing to render".into()),
        }],
    };
    (training, rendering)
}

fn render_rows(device: &Arc<dyn Device>, plan: &Plan, data: &Path, dir: &Path, progress: &mut Progress) -> Vec<RenderRow> {
    progress.stage("trade-offs: render settings", 1.0);
    let loaded = runs::load(device, dir).and_then(|f| Ok((f, runs::test_split(data)?)));
    let (mut field, test) = match loaded {
        Ok(v) => v,
        Err(e) => {
            return vec![RenderRow { setting: DEFAULT.into(), is_default: true, rendering: None, pareto: false, error: Some(e.to_string()) }]
        }
    };
    let mut rows: Vec<RenderRow> = render_settings(plan)
        .into_iter()
        .map(|(label, s)| {
            let r: Result<Rendering, BenchError> = runs::render(&mut field, &test, plan.eval_views, s, plan.render_repeats);
            RenderRow {
                is_default: label == DEFAULT,
                setting: label,
                pareto: false,
                rendering: r.as_ref().ok().copied(),
                error: r.err().map(|e| e.to_string()),
            }
        })
        .collect();
    let points: Vec<Option<(f64, f64)>> = rows.iter().map(|r| r.rendering.map(|x| (x.ms_per_frame, x.psnr))).collect();
    for (i, on) in pareto_front(&points).into_iter().enumerate() {
        rows[i].pareto = on;
    }
    rows
}

/// Mark the training rows on the upper envelope of the PSNR-vs-seconds
/// curves (see [`TrainingRow::pareto`]).
fn mark_training_front(rows: &mut [TrainingRow]) {
    let curves: Vec<&[CurvePoint]> = rows.iter().map(|r| r.run.as_ref().map_or(&[][..], |t| &t.curve[..])).collect();
    let best_by = |curve: &[CurvePoint], t: f64| {
        curve.iter().filter(|p| p.seconds <= t && p.psnr.is_finite()).map(|p| p.psnr).fold(f64::NEG_INFINITY, f64::max)
    };
    let on: Vec<bool> = (0..rows.len())
        .map(|i| {
            curves[i].iter().filter(|p| p.seconds > 0.0 && p.psnr.is_finite()).any(|p| {
                (0..rows.len()).filter(|&j| j != i).all(|j| best_by(curves[j], p.seconds) <= p.psnr)
            })
        })
        .collect();
    for (row, on) in rows.iter_mut().zip(on) {
        row.pareto = on;
    }
}

/// Points (cost: less is better, quality: more is better) no other point
/// beats on both.
pub fn pareto_front(points: &[Option<(f64, f64)>]) -> Vec<bool> {
    points
        .iter()
        .map(|p| match p {
            None => false,
            Some((c, q)) => !points.iter().flatten().any(|(c2, q2)| (c2 <= c && q2 >= q) && (c2 < c || q2 > q)),
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::pareto_front;

    #[test]
    fn the_front_keeps_only_points_nothing_beats_on_both_axes() {
        let pts = [Some((1.0, 20.0)), Some((2.0, 25.0)), Some((2.0, 24.0)), Some((3.0, 25.0)), None, Some((0.5, 10.0))];
        assert_eq!(pareto_front(&pts), vec![true, true, false, false, false, true]);
    }
}
