//! Validation of everything a user hands the device, done once for every
//! backend, so a bad call is the same clear error everywhere and never
//! reaches a driver: allocation sizes, kernels against the device's limits
//! (at build time), and commands against their kernel's reflected interface
//! and the device's limits (at submit time).

use yamata_kernelgen::{BindingKind, EntryInterface};

use crate::hal::FloatAtomics;
use crate::{Capabilities, Command, Error, Result};

/// Check an allocation size: a non-zero multiple of 4 bytes (every API's
/// storage buffers are made of 32-bit words here), at most the device's
/// largest buffer (a bigger one could not be bound however much memory is
/// free, so it is the caller's size that is wrong, not the device's memory).
pub(crate) fn validate_alloc(bytes: u64, caps: &Capabilities) -> Result<()> {
    if bytes == 0 || !bytes.is_multiple_of(4) {
        return Err(Error::BufferRange(format!(
            "buffer size {bytes} must be a non-zero multiple of 4 bytes"
        )));
    }
    if bytes > caps.max_buffer_bytes {
        return Err(Error::BufferRange(format!(
            "{bytes} bytes exceeds the device's largest buffer ({} bytes)",
            caps.max_buffer_bytes
        )));
    }
    Ok(())
}

/// Refuse a kernel the device cannot run, before any driver sees it.
pub(crate) fn validate_kernel(
    interface: &EntryInterface,
    caps: &Capabilities,
    float_atomics: FloatAtomics,
    device: &str,
) -> Result<()> {
    let unsupported = |feature: String| Error::Unsupported {
        device: device.into(),
        kernel: format!("{}::{}", interface.family, interface.entry),
        feature,
    };
    if let (true, FloatAtomics::Missing { feature }) = (interface.uses_float_atomics, float_atomics) {
        return Err(unsupported(format!("float atomics ({feature})")));
    }
    let size = interface.workgroup_size;
    if (0..3).any(|axis| size[axis] > caps.max_workgroup_size[axis])
        || interface.invocations() > caps.max_workgroup_invocations
    {
        return Err(unsupported(format!(
            "a {}x{}x{} workgroup (the device takes {:?}, {} invocations in all)",
            size[0], size[1], size[2], caps.max_workgroup_size, caps.max_workgroup_invocations
        )));
    }
    if interface.workgroup_memory_bytes > caps.shared_memory_bytes {
        return Err(unsupported(format!(
            "{} bytes of workgroup memory (the device has {})",
            interface.workgroup_memory_bytes, caps.shared_memory_bytes
        )));
    }
    Ok(())
}

/// Check a command against its kernel's interface and the device's limits.
pub(crate) fn validate_command(cmd: &Command<'_>, caps: &Capabilities) -> Result<()> {
    match *cmd {
        Command::Fill { buffer, offset, size, .. } => buffer.check_range(offset, size),
        Command::Copy { src, src_offset, dst, dst_offset, size } => {
            src.check_range(src_offset, size)?;
            dst.check_range(dst_offset, size)?;
            if src.same(dst) {
                let (a, b) = (src_offset, dst_offset);
                if a < b + size && b < a + size {
                    return Err(Error::BufferRange("copy between overlapping ranges".into()));
                }
            }
            Ok(())
        }
        Command::Dispatch { kernel, buffers, params, groups } => {
            let iface = kernel.interface();
            let bad = |reason: String| Error::InvalidLaunch { kernel: kernel.name(), reason };
            let storage: Vec<_> = iface.storage_bindings().collect();
            if buffers.len() != storage.len() {
                return Err(bad(format!(
                    "{} buffers given, the kernel binds {} ({})",
                    buffers.len(),
                    storage.len(),
                    storage.iter().map(|b| b.name.as_str()).collect::<Vec<_>>().join(", ")
                )));
            }
            for (buf, b) in buffers.iter().zip(&storage) {
                if buf.size() < b.min_size {
                    return Err(bad(format!(
                        "`{}` needs at least {} bytes, got {}",
                        b.name,
                        b.min_size,
                        buf.size()
                    )));
                }
                if let Some(stride) = b.runtime_array_stride {
                    if buf.size() % u64::from(stride) != 0 {
                        return Err(bad(format!(
                            "`{}` is an array of {stride}-byte elements; {} bytes is not a whole number of them",
                            b.name,
                            buf.size()
                        )));
                    }
                }
            }
            // The same buffer bound twice where one binding writes would alias
            // on some APIs and not others: refuse it everywhere.
            for (i, a) in buffers.iter().enumerate() {
                for (j, b) in buffers.iter().enumerate().skip(i + 1) {
                    let writes = storage[i].kind == BindingKind::StorageReadWrite
                        || storage[j].kind == BindingKind::StorageReadWrite;
                    if writes && a.same(b) {
                        return Err(bad(format!(
                            "the same buffer is bound to `{}` and `{}`, and one is written",
                            storage[i].name, storage[j].name
                        )));
                    }
                }
            }
            let want = iface.uniform_size();
            if params.len() as u64 != want {
                return Err(bad(format!(
                    "parameter block is {want} bytes, {} given",
                    params.len()
                )));
            }
            #[allow(clippy::needless_range_loop)] // three parallel arrays
            for axis in 0..3 {
                if groups[axis] == 0 || groups[axis] > caps.max_workgroups[axis] {
                    return Err(bad(format!(
                        "{} workgroups on axis {axis}; the device takes 1..={}",
                        groups[axis], caps.max_workgroups[axis]
                    )));
                }
                if iface.workgroup_size[axis] > caps.max_workgroup_size[axis] {
                    return Err(bad(format!(
                        "workgroup size {} on axis {axis} exceeds the device's {}",
                        iface.workgroup_size[axis], caps.max_workgroup_size[axis]
                    )));
                }
            }
            if iface.invocations() > caps.max_workgroup_invocations {
                return Err(bad(format!(
                    "{} invocations per workgroup; the device takes {}",
                    iface.invocations(),
                    caps.max_workgroup_invocations
                )));
            }
            if iface.workgroup_memory_bytes > caps.shared_memory_bytes {
                return Err(bad(format!(
                    "{} bytes of workgroup memory; the device has {}",
                    iface.workgroup_memory_bytes, caps.shared_memory_bytes
                )));
            }
            // WGSL's invocation ids are u32: a larger grid would wrap them.
            for (axis, (&g, &size)) in groups.iter().zip(&iface.workgroup_size).enumerate() {
                let global = u64::from(g) * u64::from(size);
                if global > u64::from(u32::MAX) {
                    return Err(bad(format!(
                        "{global} invocations on axis {axis}; invocation ids are 32-bit"
                    )));
                }
            }
            Ok(())
        }
    }
}

#[cfg(test)]
mod tests {
    use yamata_kernelgen::families::{PRIMITIVES, REDUCE};
    use yamata_kernelgen::Specialization;

    use super::{validate_kernel, FloatAtomics};
    use crate::{Capabilities, Error};

    fn caps() -> Capabilities {
        Capabilities {
            subgroup_size: Some(32),
            max_workgroup_invocations: 1024,
            max_workgroup_size: [1024, 1024, 64],
            max_workgroups: [65535; 3],
            shared_memory_bytes: 32 << 10,
            max_buffer_bytes: 1 << 30,
            float_atomics: false,
            f16: false,
            cooperative_matrix: false,
            timestamps: true,
        }
    }

    /// No device here lacks float atomics without emulating them, so the
    /// refusal is checked on made-up capabilities.
    #[test]
    fn float_atomic_kernels_need_float_atomics() {
        let family = yamata_kernelgen::compile(&REDUCE, &Specialization::new()).unwrap();
        let sum = family.interface("sum").unwrap();
        assert!(sum.uses_float_atomics);
        assert!(validate_kernel(&sum, &caps(), FloatAtomics::Native, "test").is_ok());
        assert!(validate_kernel(&sum, &caps(), FloatAtomics::Emulated, "test").is_ok());
        let missing = FloatAtomics::Missing { feature: "an extension" };
        let err = validate_kernel(&sum, &caps(), missing, "test").unwrap_err();
        assert!(
            matches!(&err, Error::Unsupported { feature, .. } if feature.contains("float atomics") && feature.contains("an extension")),
            "{err}"
        );
    }

    #[test]
    fn oversized_workgroups_are_refused() {
        let spec: Specialization = [("WORKGROUP_SIZE".to_string(), 2048.0)].into();
        let family = yamata_kernelgen::compile(&PRIMITIVES, &spec).unwrap();
        let axpy = family.interface("axpy").unwrap();
        let err = validate_kernel(&axpy, &caps(), FloatAtomics::Native, "test").unwrap_err();
        assert!(matches!(err, Error::Unsupported { .. }), "{err}");
    }
}
