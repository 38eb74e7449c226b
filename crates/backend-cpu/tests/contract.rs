//! The device contract (`yamata_compute::testing`) on the cpu device.

use std::sync::{Arc, OnceLock};

use yamata_compute::testing::ContractTarget;
use yamata_compute::{BackendKind, Device};

struct Cpu;

impl ContractTarget for Cpu {
    const BACKEND: BackendKind = BackendKind::Cpu;
    // One Rust implementation per entry point of `kernels/`; the binding
    // checks the contract runs on its own kernel are in
    // `cpu_device::buffers_are_checked_against_the_reflected_bindings`.
    const BUILDS_ANY_WGSL: bool = false;

    /// One device shared by the tests of this binary (they run on parallel
    /// threads, as the contract's other targets do); host memory needs no
    /// driver, so it never skips.
    fn device() -> Option<Arc<dyn Device>> {
        static DEVICE: OnceLock<Arc<dyn Device>> = OnceLock::new();
        Some(DEVICE.get_or_init(|| Arc::new(yamata_backend_cpu::device())).clone())
    }

    /// Every cpu device is a core device of its own: its objects are
    /// foreign to the first.
    fn another_device() -> Arc<dyn Device> {
        Arc::new(yamata_backend_cpu::device())
    }
}

yamata_compute::device_contract_tests!(Cpu);
