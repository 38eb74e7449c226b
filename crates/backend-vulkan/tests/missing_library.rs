//! `YAMATA_VULKAN_LIBRARY` pointing at a library that does not exist must
//! give a `MissingDriver` error naming the package, never a crash.
//!
//! Its own test binary (its own process) with a single test, so setting the
//! variable races with nothing.

use yamata_compute::{BackendKind, Error};

#[test]
fn env_override_to_a_missing_library() {
    std::env::set_var("YAMATA_VULKAN_LIBRARY", "/nonexistent/dir/libvulkan.so.1");
    let result = yamata_backend_vulkan::devices();
    std::env::remove_var("YAMATA_VULKAN_LIBRARY");
    match result {
        Err(Error::MissingDriver {
            backend,
            what,
            package,
            detail,
        }) => {
            assert_eq!(backend, BackendKind::Vulkan);
            assert_eq!(what, "libvulkan.so.1");
            assert_eq!(package, "libvulkan1 mesa-vulkan-drivers");
            assert!(
                detail.contains("/nonexistent/dir/libvulkan.so.1"),
                "{detail}"
            );
            // The message a user sees says what to install.
            let shown = Error::MissingDriver {
                backend,
                what,
                package,
                detail,
            }
            .to_string();
            assert!(
                shown.contains("apt-get install libvulkan1 mesa-vulkan-drivers"),
                "{shown}"
            );
        }
        Err(other) => panic!("expected MissingDriver, got {other}"),
        Ok(devices) => panic!(
            "loaded {} devices from a library that does not exist",
            devices.len()
        ),
    }
}
