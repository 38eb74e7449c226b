//! The device contract (`yamata_compute::testing`) on the first OpenCL device.

mod common;

use std::sync::Arc;

use yamata_compute::testing::ContractTarget;
use yamata_compute::{BackendKind, Device};

struct OpenCl;

impl ContractTarget for OpenCl {
    const BACKEND: BackendKind = BackendKind::OpenCl;

    fn device() -> Option<Arc<dyn Device>> {
        common::device().map(|d| d as Arc<dyn Device>)
    }

    /// A second enumeration makes a second context: its objects are foreign
    /// to the first.
    fn another_device() -> Arc<dyn Device> {
        match yamata_backend_opencl::devices() {
            Ok(mut devices) => devices.remove(0),
            Err(e) => panic!("a second OpenCL device: {e}"),
        }
    }
}

yamata_compute::device_contract_tests!(OpenCl);
