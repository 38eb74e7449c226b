//! What the Vulkan driver itself is checked for (the device contract is in
//! `contract.rs`): capabilities as lavapipe reports them, the validation
//! layer being on where installed, and a missing library.

mod common;

use common::device;
use yamata_backend_vulkan::{devices_with, validation_layer_active, InstanceOptions};
use yamata_compute::{BackendKind, DeviceType, Error};

#[test]
fn capabilities_are_the_drivers() {
    let Some(dev) = device() else { return };
    let info = dev.info();
    let caps = &info.caps;
    assert_eq!(info.backend, BackendKind::Vulkan);
    assert!(caps.max_workgroup_invocations >= 128, "{caps:?}");
    assert!(caps.max_workgroups.iter().all(|&g| g >= 65535), "{caps:?}");
    assert!(caps.shared_memory_bytes >= 16384, "{caps:?}");
    if info.name.contains("llvmpipe") {
        // Measured on lavapipe (docs/design.md, "Drivers and crates").
        assert_eq!(info.device_type, DeviceType::Cpu);
        assert_eq!(caps.subgroup_size, Some(8));
        assert!(
            caps.f16 && caps.float_atomics && caps.timestamps,
            "{caps:?}"
        );
        assert!(!caps.cooperative_matrix);
        assert_eq!(caps.shared_memory_bytes, 32 << 10);
        assert_eq!(caps.max_workgroup_invocations, 1024);
        assert_eq!(caps.max_buffer_bytes, 1 << 27, "maxStorageBufferRange");
        assert!(info.driver.contains("Mesa"), "{}", info.driver);
    }
}

#[test]
fn validation_layer_is_on_where_installed() {
    let Some(_dev) = device() else { return };
    let manifest =
        std::path::Path::new("/usr/share/vulkan/explicit_layer.d/VkLayer_khronos_validation.json");
    if manifest.exists() {
        assert!(
            validation_layer_active(),
            "the layer is installed but was not enabled"
        );
    } else if yamata_compute::ci::is_ci() {
        panic!("CI and vulkan-validationlayers is not installed: zero validation errors would mean nothing");
    } else {
        eprintln!("vulkan-validationlayers not installed: zero validation errors mean little");
    }
}

#[test]
fn missing_library_is_a_missing_driver_error() {
    let options = InstanceOptions {
        validation: false,
        library: Some("/nonexistent/libvulkan.so.1".into()),
        ..InstanceOptions::default()
    };
    let err = devices_with(&options).unwrap_err();
    match err {
        Error::MissingDriver {
            backend,
            what,
            package,
            detail,
        } => {
            assert_eq!(backend, BackendKind::Vulkan);
            assert_eq!(what, "libvulkan.so.1");
            assert_eq!(package, "libvulkan1 mesa-vulkan-drivers");
            assert!(detail.contains("/nonexistent/libvulkan.so.1"), "{detail}");
        }
        other => panic!("expected MissingDriver, got {other}"),
    }
}
