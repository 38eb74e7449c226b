//! The device contract (`yamata_compute::testing`) on the first wgpu device.

mod common;

use std::sync::Arc;

use yamata_compute::testing::ContractTarget;
use yamata_compute::{BackendKind, Device};

struct Wgpu;

impl ContractTarget for Wgpu {
    const BACKEND: BackendKind = BackendKind::Wgpu;

    fn device() -> Option<Arc<dyn Device>> {
        common::device()
    }

    fn another_device() -> Arc<dyn Device> {
        match yamata_backend_wgpu::devices() {
            Ok(mut devices) => devices.remove(0),
            Err(e) => panic!("a second wgpu device: {e}"),
        }
    }
}

yamata_compute::device_contract_tests!(Wgpu);
