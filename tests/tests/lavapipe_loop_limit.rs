//! llvmpipe (lavapipe, under Vulkan and wgpu) ends an invocation's loops
//! once they have run 65535 iterations together (Mesa's
//! `LP_MAX_TGSI_LOOP_ITERATIONS`), without an error: the hash grid's
//! per-level backward, whose invocations loop over the whole batch, summed
//! only a prefix of the points there (found by the full-size bench, 2^17
//! points under ash; 2^15 under wgpu, whose loops count more). The device says so (`DeviceInfo::max_loop_iterations`), the
//! per-level backward refuses a batch past it with an error naming the
//! driver, and neither the device default nor the autotune picks it there.
//! The MLP's grid-strided kernels loop over tiles / groups tiles: a capped
//! grid (the reductions' slices, `set_max_workgroups`) gets at least as
//! many groups as keep each invocation under the limit.
//! Each test runs under ash and under wgpu, whose loops llvmpipe counts
//! differently (see `HashGrid::per_level_loop_iterations`). Without a
//! Vulkan driver the test prints why and passes, except in CI.

use yamata::{BackendKind, Recording, TypedBuffer};
use yamata_conformance::cases::device_or_skip;
use yamata_nerf::model::hash_grid::{BackwardMode, HashGrid, HashGridConfig};
use yamata_nerf::model::mlp::{Mlp, MlpConfig, MlpVariant, OutputActivation, WeightGradReduction};
use yamata_nerf::model::ModelError;

/// The per-level backward of `n` points with dL/dencoding = 1: the sum of
/// the table gradient (1 per point, level and feature: 4 n). The points
/// lie at the origin, half a cell from every level's vertices, so every
/// corner weight is 1/8 and the sums are exact.
fn per_level_backward(device: &dyn yamata::Device, n: usize) -> Result<f64, ModelError> {
    let config = HashGridConfig { log2_hashmap_size: 12, n_levels: 2, ..HashGridConfig::default() };
    let mut grid = HashGrid::new(device, config)?;
    grid.set_backward_mode(BackwardMode::PerLevel);
    let positions = TypedBuffer::from_slice(device, &vec![0.0f32; 3 * n])?;
    let d_out = TypedBuffer::from_slice(device, &vec![1.0f32; n * grid.output_width() as usize])?;
    let mut rec = Recording::new();
    grid.record_zero_grads(&mut rec);
    grid.record_backward(&mut rec, device, positions.buffer(), n as u32, d_out.buffer())?;
    rec.submit(device, Default::default())?;
    Ok(grid.read_grads(device)?.iter().map(|&g| f64::from(g)).sum())
}

/// llvmpipe through `kind` (Vulkan: ash; wgpu: its Vulkan backend).
fn llvmpipe(kind: BackendKind) -> Option<std::sync::Arc<dyn yamata::Device>> {
    let device = device_or_skip(kind, "the lavapipe loop limit")?;
    if !device.info().name.contains("llvmpipe") {
        eprintln!("skipping: {} is not llvmpipe", device.info().name);
        return None;
    }
    Some(device)
}

/// The density MLP's output and weight gradients on `n` rows of a fixed
/// pattern, its grid capped at `max_groups`.
fn mlp_train_step(
    device: &dyn yamata::Device,
    n: usize,
    reduction: WeightGradReduction,
    max_groups: Option<u32>,
) -> (Vec<f32>, Vec<f32>) {
    let config = MlpConfig::new(32, 16, 64, 1, OutputActivation::None);
    let variant = MlpVariant { reduction, ..MlpVariant::for_device(device, &config) };
    let mut mlp = Mlp::with_variant(device, &config, n as u32, variant).unwrap();
    mlp.set_max_workgroups(max_groups);
    mlp.init(device, 7).unwrap();
    let x: Vec<f32> = (0..n * 32).map(|i| (i * 37 % 101) as f32 / 50.0 - 1.0).collect();
    let dy: Vec<f32> = (0..n * 16).map(|i| (i * 13 % 29) as f32 / 14.0 - 1.0).collect();
    let x = TypedBuffer::from_slice(device, &x).unwrap();
    let dy = TypedBuffer::from_slice(device, &dy).unwrap();
    let y = TypedBuffer::<f32>::new(device, n * 16).unwrap();
    let mut rec = Recording::new();
    mlp.record_zero_grads(&mut rec);
    mlp.record_forward(&mut rec, device, x.buffer(), n as u32, y.buffer()).unwrap();
    mlp.record_backward(&mut rec, device, x.buffer(), n as u32, dy.buffer(), None).unwrap();
    rec.submit(device, Default::default()).unwrap();
    (y.read(device).unwrap(), mlp.grads(device).unwrap())
}

#[test]
fn the_mlps_capped_grids_stay_under_llvmpipes_loop_limit() {
    for kind in [BackendKind::Vulkan, BackendKind::Wgpu] {
        let Some(device) = llvmpipe(kind) else { continue };
        mlp_capped_grids(device.as_ref());
    }
}

fn mlp_capped_grids(d: &dyn yamata::Device) {
    // 2^14 rows in one workgroup is 1024 tiles in one invocation's loop:
    // without the floor on the groups the forward wrote only a prefix of
    // the rows (the rest stayed unwritten) and the backward summed a
    // prefix (first seen with Slices(16) at 2^18 rows, 2^17 right).
    let n = 1 << 14;
    let (y, grads) = mlp_train_step(d, n, WeightGradReduction::Atomic, None);
    let scale = grads.iter().fold(0.0f32, |m, g| m.max(g.abs()));
    for (reduction, cap) in [(WeightGradReduction::Atomic, Some(1)), (WeightGradReduction::Slices(2), Some(1))] {
        let (y_capped, grads_capped) = mlp_train_step(d, n, reduction, cap);
        // Each row's forward is the same arithmetic whatever the grid.
        assert!(y == y_capped, "{reduction:?}, {cap:?} groups: the forward differs");
        // Other summation orders: 1e-5 of the largest gradient (the sums of
        // 2^14 rows; orders differed by ~2e-6 of it at this size).
        let worst = grads.iter().zip(&grads_capped).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
        assert!(worst <= 1e-5 * scale, "{reduction:?}, {cap:?} groups: gradients off by {worst:e} of {scale:e}");
    }
}

#[test]
fn an_mlp_whose_one_sample_passes_llvmpipes_loop_limit_is_refused() {
    for kind in [BackendKind::Vulkan, BackendKind::Wgpu] {
        let Some(device) = llvmpipe(kind) else { continue };
        mlp_refused(device.as_ref());
    }
}

fn mlp_refused(d: &dyn yamata::Device) {
    // The naive backward of W = 128, H = 3 loops ~80k times for one sample.
    let config = MlpConfig { otype: yamata_nerf::model::mlp::MlpKind::NaiveMLP, ..MlpConfig::new(32, 16, 128, 3, OutputActivation::None) };
    let mlp = Mlp::with_variant(d, &config, 16, MlpVariant::for_device(d, &config)).unwrap();
    let x = TypedBuffer::from_slice(d, &[0.5f32; 16 * 32]).unwrap();
    let y = TypedBuffer::<f32>::new(d, 16 * 16).unwrap();
    let mut rec = Recording::new();
    let e = mlp.record_forward(&mut rec, d, x.buffer(), 16, y.buffer()).expect_err("refused, never truncated");
    assert!(matches!(e, ModelError::LoopLimit { .. }), "{e}");
    assert!(e.to_string().contains("naive kernels") && e.to_string().contains("65535"), "{e}");
    // H = 2 fits.
    let config = MlpConfig { n_hidden_layers: 2, ..config };
    let mlp = Mlp::with_variant(d, &config, 16, MlpVariant::for_device(d, &config)).unwrap();
    mlp.record_forward(&mut rec, d, x.buffer(), 16, y.buffer()).unwrap();
    // The tiled kernels loop per tile, not per weight: W = 128 with the
    // most hidden layers (64; ~29k iterations a tile) fits.
    let deep = MlpConfig::new(32, 16, 128, 64, OutputActivation::None);
    let mlp = Mlp::with_variant(d, &deep, 16, MlpVariant::for_device(d, &deep)).unwrap();
    mlp.record_forward(&mut rec, d, x.buffer(), 16, y.buffer()).unwrap();
}

#[test]
fn the_per_level_backward_refuses_batches_past_llvmpipes_loop_limit() {
    // The largest batch the check lets through: 43688 points under ash and
    // 17472 under wgpu (its loop bounding keeps the corner loops from being
    // unrolled), a few under the 43691 and 17476 an invocation was measured
    // to sum before the cap ended it. It sums all of its points, and one
    // quad more is refused.
    for (kind, fits) in [(BackendKind::Vulkan, 43_688usize), (BackendKind::Wgpu, 17_472)] {
        let Some(device) = llvmpipe(kind) else { continue };
        let d = device.as_ref();
        assert_eq!(d.info().max_loop_iterations(), Some(65535));
        let sum = per_level_backward(d, fits).unwrap_or_else(|e| panic!("{kind:?}: {fits} points fit under the limit: {e}"));
        assert_eq!(sum, 4.0 * fits as f64, "{kind:?}: {fits} points summed whole");
        let e = per_level_backward(d, fits + 4).expect_err("one quad more passes the limit");
        assert!(matches!(e, ModelError::LoopLimit { .. }), "{e}");
        let text = e.to_string();
        assert!(text.contains("llvmpipe") && text.contains("65535") && text.contains("per-level"), "{text}");
        assert_ne!(BackwardMode::for_device(d), BackwardMode::PerLevel);
    }
}
