//! Launch validation shared by every backend, so a bad dispatch is the same
//! clear error everywhere and never reaches a driver.

use yamata_kernelgen::BindingKind;

use crate::{Capabilities, Command, Error, Result};

/// Workgroups needed to cover `n` items with `per_group` items each, capped
/// at `max` (kernels in `kernels/` loop over the grid, so a capped grid still
/// covers every item).
pub fn groups_for(n: u64, per_group: u32, max: u32) -> u32 {
    let g = n.div_ceil(u64::from(per_group.max(1)));
    g.clamp(1, u64::from(max.max(1))) as u32
}

/// Check a command against its kernel's interface and the device's limits.
pub fn validate_command(cmd: &Command<'_>, caps: &Capabilities) -> Result<()> {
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
            Ok(())
        }
    }
}
