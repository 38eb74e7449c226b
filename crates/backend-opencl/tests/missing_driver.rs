//! What a machine without an OpenCL driver gets: a clear error, no crash.
//!
//! The library itself cannot be hidden from a process here: cl3's loader
//! tries the paths in `OPENCL_DYLIB_PATH` first but always falls back to
//! `libOpenCL.so.1` from the system, so "no libOpenCL" is covered by a unit
//! test of the error mapping (src/error.rs). What can be made missing is the
//! driver behind the loader: with `OCL_ICD_VENDORS` pointing nowhere,
//! ocl-icd finds no ICD and reports no platform, which must be
//! `Error::NoDevice` naming the package to install. ocl-icd reads the
//! variable once per process, so the check runs in a child process.

mod common;

use yamata_compute::Error;

const CHILD: &str = "YAMATA_OPENCL_MISSING_ICD_CHILD";

#[test]
fn no_icd_is_no_device_naming_the_package() {
    if std::env::var_os(CHILD).is_some() {
        match yamata_backend_opencl::devices() {
            Err(Error::NoDevice { reason, .. }) => {
                assert!(reason.contains("pocl-opencl-icd"), "{reason}");
                println!("NoDevice: {reason}");
            }
            Err(e @ Error::MissingDriver { .. }) => {
                panic!("the parent saw a library; the child got {e}")
            }
            Err(e) => panic!("expected NoDevice, got {e}"),
            Ok(d) => panic!("expected NoDevice, got {} devices", d.len()),
        }
        return;
    }
    // Only meaningful where the loader and a driver are present.
    if common::device().is_none() {
        return;
    }
    let exe = std::env::current_exe().expect("test executable");
    let out = std::process::Command::new(exe)
        .args([
            "--exact",
            "no_icd_is_no_device_naming_the_package",
            "--nocapture",
            "--test-threads=1",
        ])
        .env(CHILD, "1")
        .env("OCL_ICD_VENDORS", "/nonexistent/yamata-no-icd")
        .output()
        .expect("run child");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "child failed:\n{text}");
    assert!(
        text.contains("NoDevice: "),
        "the child did not run the check:\n{text}"
    );
}
