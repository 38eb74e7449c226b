//! The device contract (`yamata_compute::testing`) on the first Vulkan
//! device, under the validation layer: every check must also leave the
//! layer silent.

mod common;

use std::sync::Arc;

use yamata_compute::testing::ContractTarget;
use yamata_compute::{BackendKind, Device};

struct Vulkan;

impl ContractTarget for Vulkan {
    const BACKEND: BackendKind = BackendKind::Vulkan;

    fn device() -> Option<Arc<dyn Device>> {
        common::device()
    }

    fn another_device() -> Arc<dyn Device> {
        match yamata_backend_vulkan::devices_with(&common::validated()) {
            Ok(mut devices) => devices.remove(0),
            Err(e) => panic!("a second Vulkan device: {e}"),
        }
    }

    fn after_each() {
        common::assert_no_validation_errors();
    }
}

yamata_compute::device_contract_tests!(Vulkan);
