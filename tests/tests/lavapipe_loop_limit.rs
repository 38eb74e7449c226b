//! llvmpipe (lavapipe, under Vulkan and wgpu) ends an invocation's loops
//! once they have run 65535 iterations together (Mesa's
//! `LP_MAX_TGSI_LOOP_ITERATIONS`), without an error: the hash grid's
//! per-level backward, whose invocations loop over the whole batch, summed
//! only the first ~52k points there (found by the full-size bench, 2^17
//! points). The device says so (`DeviceInfo::max_loop_iterations`), the
//! per-level backward refuses a batch past it with an error naming the
//! driver, and neither the device default nor the autotune picks it there.
//! Without a Vulkan driver the test prints why and passes, except in CI.

use yamata::{BackendKind, Recording, TypedBuffer};
use yamata_conformance::cases::device_or_skip;
use yamata_nerf::model::hash_grid::{BackwardMode, HashGrid, HashGridConfig};
use yamata_nerf::model::ModelError;

fn per_level_backward(device: &dyn yamata::Device, n: usize) -> Result<(), ModelError> {
    let config = HashGridConfig { log2_hashmap_size: 12, n_levels: 2, ..HashGridConfig::default() };
    let mut grid = HashGrid::new(device, config)?;
    grid.set_backward_mode(BackwardMode::PerLevel);
    let positions = TypedBuffer::from_slice(device, &vec![0.5f32; 3 * n])?;
    let d_out = TypedBuffer::from_slice(device, &vec![1.0f32; n * grid.output_width() as usize])?;
    let mut rec = Recording::new();
    grid.record_backward(&mut rec, device, positions.buffer(), n as u32, d_out.buffer())?;
    rec.submit(device, Default::default())?;
    Ok(())
}

#[test]
fn the_per_level_backward_refuses_batches_past_llvmpipes_loop_limit() {
    let Some(device) = device_or_skip(BackendKind::Vulkan, "the lavapipe loop limit") else { return };
    let d = device.as_ref();
    if !d.info().name.contains("llvmpipe") {
        eprintln!("skipping: {} is not llvmpipe", d.info().name);
        return;
    }
    assert_eq!(d.info().max_loop_iterations(), Some(65535));
    per_level_backward(d, 1 << 15).unwrap_or_else(|e| panic!("2^15 points fit under the limit: {e}"));
    let e = per_level_backward(d, 1 << 16).expect_err("2^16 points pass the limit");
    assert!(matches!(e, ModelError::LoopLimit { .. }), "{e}");
    let text = e.to_string();
    assert!(text.contains("llvmpipe") && text.contains("65535") && text.contains("per-level"), "{text}");
    assert_ne!(BackwardMode::for_device(d), BackwardMode::PerLevel);
}
