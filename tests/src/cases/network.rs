//! The instant-NGP network end to end: its glue kernels against the
//! oracle, and the whole model fitted to a fixed random batch (the loss
//! must fall by 10x; the curves of all backends must agree early on, which
//! tests/tests/network_fit.rs checks across devices).

use rand::Rng;
use yamata::{Device, Recording, SubmitOptions, TypedBuffer};
use yamata::kernels::network::{Backward, Forward, GlueParams};
use yamata::kernels::EntryPoint;
use yamata_nerf::model::adam::{Adam, AdamConfig};
use yamata_nerf::model::hash_grid::HashGridConfig;
use yamata_nerf::model::loss::{Loss, LossBatch, LossConfig};
use yamata_nerf::model::network::{NerfNetwork, NetworkBatch, NetworkConfig, DENSITY_OUTPUT_WIDTH};
use yamata_reference::network as oracle;

use super::{CaseResult, Outcome};
use crate::compare::{to_f64, Comparison};
use crate::{inputs, tolerance};

const SH_WIDTH: usize = 16;
const DW: usize = DENSITY_OUTPUT_WIDTH as usize;

pub fn glue(device: &dyn Device) -> CaseResult {
    let mut rng = inputs::rng("network.glue");
    let n = 1001;
    // Logits across the clamp (+-15) and beyond f32's exp range (+-100).
    let mut density: Vec<f32> = inputs::uniform_f32(&mut rng, n * DW, -3.0, 3.0);
    for (i, v) in [-100.0f32, -20.0, -15.0, 15.0, 20.0, 80.0].into_iter().enumerate() {
        density[i * DW] = v;
    }
    let sh = inputs::uniform_f32(&mut rng, n * SH_WIDTH, -1.0, 1.0);
    let d_sigma = inputs::uniform_f32(&mut rng, n, -1.0, 1.0);
    let d_color = inputs::uniform_f32(&mut rng, n * (DW + SH_WIDTH), -1.0, 1.0);
    let spec = Default::default();
    let fw = Forward::kernel(device, &spec)?;
    let bw = Backward::kernel(device, &spec)?;
    let b_density = TypedBuffer::from_slice(device, &density)?;
    let b_sh = TypedBuffer::from_slice(device, &sh)?;
    let b_sigma = TypedBuffer::<f32>::new(device, n)?;
    let b_color = TypedBuffer::<f32>::new(device, n * (DW + SH_WIDTH))?;
    let b_d_sigma = TypedBuffer::from_slice(device, &d_sigma)?;
    let b_d_color = TypedBuffer::from_slice(device, &d_color)?;
    let b_d_density = TypedBuffer::<f32>::new(device, n * DW)?;
    let params = GlueParams { n: n as u32 };
    let mut rec = Recording::new();
    let forward = Forward { fw_density_out: &b_density, fw_sh: &b_sh, fw_sigma: &b_sigma, fw_color_in: &b_color };
    fw.dispatch_items(&mut rec, device, &forward, &params, n as u64);
    let backward =
        Backward { bw_density_out: &b_density, bw_d_sigma: &b_d_sigma, bw_d_color_in: &b_d_color, bw_d_density_out: &b_d_density };
    bw.dispatch_items(&mut rec, device, &backward, &params, n as u64);
    rec.submit(device, SubmitOptions::default())?;

    let (want_sigma, want_color) = oracle::forward(&density, &sh, DW, SH_WIDTH);
    let want_d = oracle::backward(&density, &d_sigma, &d_color, DW, SH_WIDTH);
    // exp: the Vulkan precision bound 2 (3 + 2|x|) u relative (tolerance.rs);
    // above f32's range the result is +inf on both sides; copies are exact.
    let exp_bound = |x: f32, v: f64| {
        if v.is_infinite() { 0.0 } else { 2.0 * (3.0 + 2.0 * f64::from(x.abs())) * tolerance::U * v.abs() + tolerance::UNDERFLOW }
    };
    let got_sigma = to_f64(&b_sigma.read(device)?);
    // f32 overflows where f64 does not: compare with the f32-rounded oracle.
    let want_sigma: Vec<f64> = want_sigma.iter().map(|&v| f64::from(v as f32)).collect();
    let bound: Vec<f64> = (0..n).map(|s| exp_bound(density[s * DW], want_sigma[s])).collect();
    let forward = Comparison::new(&got_sigma, &want_sigma, &bound).merge(Comparison::uniform(
        &to_f64(&b_color.read(device)?),
        &want_color,
        tolerance::EXACT,
    ));
    let got_d = to_f64(&b_d_density.read(device)?);
    let bound: Vec<f64> = (0..n * DW)
        .map(|i| {
            if i % DW != 0 {
                return tolerance::EXACT;
            }
            let x = density[i].clamp(-15.0, 15.0);
            let term = f64::from(d_sigma[i / DW]) * f64::from(x).exp();
            // exp's error, the product's and the sum's roundings.
            exp_bound(x, term) + 2.0 * tolerance::U * (term.abs() + want_d[i].abs())
        })
        .collect();
    let backward = Comparison::new(&got_d, &want_d, &bound);
    Ok(vec![
        Outcome::new("network.glue forward", forward).with_note("sigma = exp(d0); [SH | d] copy exact"),
        Outcome::new("network.glue backward", backward).with_note("trunc_exp clamp at +-15"),
    ])
}

/// Rows of the fit-a-batch check.
pub const FIT_ROWS: usize = 512;
/// Steps of the fit-a-batch check.
pub const FIT_STEPS: usize = 200;

/// The fixed batch: positions in the unit cube, unit directions, and smooth
/// targets (sigma in [0.5, 2.5], rgb in [0.1, 0.9] depending on both).
fn fit_batch_inputs() -> (Vec<f32>, Vec<f32>, Vec<f32>, Vec<f32>) {
    let mut rng = inputs::rng("network.fit_batch");
    let mut pos = Vec::with_capacity(3 * FIT_ROWS);
    let mut dir = Vec::with_capacity(3 * FIT_ROWS);
    let mut sigma = Vec::with_capacity(FIT_ROWS);
    let mut rgb = Vec::with_capacity(3 * FIT_ROWS);
    let tau = std::f32::consts::TAU;
    for _ in 0..FIT_ROWS {
        let p: [f32; 3] = [rng.random(), rng.random(), rng.random()];
        let d = loop {
            let v: [f32; 3] = [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)];
            let len = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            if len > 0.1 && len <= 1.0 {
                break v.map(|c| c / len);
            }
        };
        pos.extend(p);
        dir.extend(d);
        sigma.push(1.0 + 0.5 * (tau * p[0]).sin() * (tau * p[1]).cos() + p[2]);
        rgb.extend([
            0.5 + 0.4 * (3.0 * p[0] + d[0]).sin(),
            0.5 + 0.4 * (2.0 * p[1] + d[1]).cos(),
            0.5 + 0.4 * (4.0 * p[2] + d[2]).sin(),
        ]);
    }
    (pos, dir, sigma, rgb)
}

/// The network the fit uses: instant-ngp's, with a 2^14 table (the batch
/// is small; this keeps the check fast on every backend).
pub fn fit_config() -> NetworkConfig {
    let mut c = NetworkConfig::instant_ngp(1.0);
    c.encoding = HashGridConfig { log2_hashmap_size: 14, max_resolution: Some(512.0), ..HashGridConfig::instant_ngp(1.0) };
    c
}

/// Train on the fixed batch for `steps` steps (one submission each) and
/// return the loss before each step: L2 on sigma plus L2 on rgb.
pub fn fit_batch_curve(device: &dyn Device, steps: usize) -> Result<Vec<f64>, String> {
    let (pos, dir, sigma_t, rgb_t) = fit_batch_inputs();
    let n = FIT_ROWS as u32;
    let e = |e: &dyn std::fmt::Display| e.to_string();
    let net = NerfNetwork::new(device, fit_config(), n, 7).map_err(|x| e(&x))?;
    let adam = Adam::new(device, AdamConfig::default(), net.param_groups()).map_err(|x| e(&x))?;
    let l2 = Loss::new(device, LossConfig::L2).map_err(|x| e(&x))?;
    let buf = |v: &[f32]| TypedBuffer::from_slice(device, v).map_err(|x| e(&x));
    let (b_pos, b_dir, b_sigma_t, b_rgb_t) = (buf(&pos)?, buf(&dir)?, buf(&sigma_t)?, buf(&rgb_t)?);
    let new = |len: usize| TypedBuffer::<f32>::new(device, len).map_err(|x| e(&x));
    let (sigma, rgb, d_sigma, d_rgb) = (new(FIT_ROWS)?, new(3 * FIT_ROWS)?, new(FIT_ROWS)?, new(3 * FIT_ROWS)?);
    let (loss_sigma, loss_rgb) = (new(1)?, new(1)?);
    let batch = NetworkBatch { positions: b_pos.buffer(), directions: b_dir.buffer(), n, sigma: sigma.buffer(), rgb: rgb.buffer(), reuse: None };
    let mut curve = Vec::with_capacity(steps);
    for _ in 0..steps {
        let mut rec = Recording::new();
        net.record_forward(&mut rec, device, batch).map_err(|x| e(&x))?;
        let sigma_batch = LossBatch {
            pred: sigma.buffer(),
            pred_stride: 1,
            target: b_sigma_t.buffer(),
            weight: None,
            grad: d_sigma.buffer(),
            grad_stride: 1,
            n_rows: n,
            channels: 1,
        };
        let rgb_batch = LossBatch {
            pred: rgb.buffer(),
            pred_stride: 3,
            target: b_rgb_t.buffer(),
            weight: None,
            grad: d_rgb.buffer(),
            grad_stride: 3,
            n_rows: n,
            channels: 3,
        };
        l2.record(&mut rec, &sigma_batch, loss_sigma.buffer()).map_err(|x| e(&x))?;
        l2.record(&mut rec, &rgb_batch, loss_rgb.buffer()).map_err(|x| e(&x))?;
        net.record_backward(&mut rec, device, b_pos.buffer(), n, d_sigma.buffer(), d_rgb.buffer()).map_err(|x| e(&x))?;
        adam.record_step(&mut rec, device);
        rec.submit(device, SubmitOptions::default()).map_err(|x| e(&x))?;
        let l = f64::from(loss_sigma.read(device).map_err(|x| e(&x))?[0]) + f64::from(loss_rgb.read(device).map_err(|x| e(&x))?[0]);
        curve.push(l);
    }
    Ok(curve)
}

/// The loss must fall by at least 10x over the fit.
pub const FIT_REDUCTION: f64 = 10.0;

pub fn fit_batch(device: &dyn Device) -> CaseResult {
    let curve = fit_batch_curve(device, FIT_STEPS).map_err(|reason| yamata::Error::InvalidLaunch {
        kernel: "network.fit_batch".into(),
        reason,
    })?;
    let first = curve.first().copied().unwrap_or(f64::NAN);
    let last = curve.last().copied().unwrap_or(f64::NAN);
    let mut c = Comparison { elements: curve.len(), ..Default::default() };
    // Pass: finite everywhere and last <= first / 10.
    let fell = last * FIT_REDUCTION <= first; // false for NaN as well
    if !curve.iter().all(|v| v.is_finite()) || !fell {
        c.failures = 1;
        c.first_failure = Some(format!("loss {first:.4e} -> {last:.4e} (needs a {FIT_REDUCTION}x fall)"));
    }
    Ok(vec![Outcome::new("network.fit_batch", c).with_note(format!(
        "{FIT_ROWS} rows, {FIT_STEPS} steps: loss {first:.3e} -> {last:.3e} ({:.0}x)",
        first / last
    ))])
}
