//! The thin backend layer under [`crate::core`], as wgpu-hal is under
//! wgpu-core: what a backend must do with its API, and nothing it could get
//! wrong on a user's behalf.
//!
//! A backend implements [`Device`] with its raw objects (a `VkBuffer` and its
//! memory, a `wgpu::Buffer`, a `cl_mem`, host memory, ...) and wraps it in a
//! [`CoreDevice`](crate::core::CoreDevice), which is what users see as a
//! [`crate::Device`]. Everything a user can get wrong (ranges, alignment,
//! objects of another device, launches that do not match the kernel's
//! reflected interface, device limits, aliasing writes) is refused by the
//! core before any method here is called; a backend never validates, never
//! downcasts a [`crate::Buffer`] and never assembles a
//! [`crate::SubmitReport`].

use std::fmt;

use yamata_kernelgen::{CompiledFamily, EntryInterface};

use crate::{DeviceInfo, Error, Result};

/// How a device runs WGSL's `atomicAdd` on `f32` in storage buffers.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FloatAtomics {
    /// In hardware (or the driver): the kernel is built as written.
    Native,
    /// As a compare-exchange loop on the u32 bits, which every device of the
    /// backend runs: kernelgen's IR pass
    /// ([`CompiledFamily::lower_float_atomics`]) before SPIR-V (Vulkan) or
    /// WGSL (wgpu), or the OpenCL C writer's own lowering (OpenCL C 1.2).
    Emulated,
    /// Not at all: kernels using them are refused, naming what is missing.
    Missing {
        /// What the device would need, as the API names it.
        feature: &'static str,
    },
}

impl FloatAtomics {
    /// The mode of a device whose backend can lower float atomics itself:
    /// native where the device has them (`native`) and `policy` allows it,
    /// the compare-exchange loop otherwise.
    pub fn choose(native: bool, policy: FloatAtomicsPolicy) -> Self {
        match (native, policy) {
            (true, FloatAtomicsPolicy::Auto) => FloatAtomics::Native,
            _ => FloatAtomics::Emulated,
        }
    }
}

impl FloatAtomics {
    /// `native`, `emulated` or `missing`: the mode in one word (JSON).
    pub fn name(self) -> &'static str {
        match self {
            FloatAtomics::Native => "native",
            FloatAtomics::Emulated => "emulated",
            FloatAtomics::Missing { .. } => "missing",
        }
    }
}

impl fmt::Display for FloatAtomics {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            FloatAtomics::Native => f.write_str("native"),
            FloatAtomics::Emulated => f.write_str("emulated, compare-exchange loop"),
            FloatAtomics::Missing { feature } => write!(f, "missing ({feature})"),
        }
    }
}

/// Which float-atomic code the Vulkan and wgpu backends build where a
/// device has native float atomics (a device without them always gets the
/// compare-exchange loop). OpenCL always emulates them and the cpu
/// reference always has them, whatever the policy.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum FloatAtomicsPolicy {
    /// Native where the device has them, emulated where it does not.
    #[default]
    Auto,
    /// Emulated everywhere: runs the lowered kernels on a device with float
    /// atomics (lavapipe), for the tests and conformance rows of that path.
    Emulated,
}

impl FloatAtomicsPolicy {
    /// The environment variable that sets the policy: `auto` (also unset or
    /// empty) or `emulated`.
    pub const ENV: &'static str = "YAMATA_FLOAT_ATOMICS";

    /// The policy from [`Self::ENV`]: the one place it is read. A value that
    /// is neither `auto` nor `emulated` is an error naming both, never a
    /// silent default.
    pub fn from_env() -> Result<Self> {
        Self::parse(std::env::var(Self::ENV).ok().as_deref()).map_err(Error::InvalidSetting)
    }

    fn parse(value: Option<&str>) -> std::result::Result<Self, String> {
        match value.map(str::trim) {
            None | Some("") => Ok(Self::Auto),
            Some(v) if v.eq_ignore_ascii_case("auto") => Ok(Self::Auto),
            Some(v) if v.eq_ignore_ascii_case("emulated") => Ok(Self::Emulated),
            Some(v) => Err(format!("{}=`{v}`: expected `auto` or `emulated`", Self::ENV)),
        }
    }
}

/// A buffer of this device as the core hands it to a command: the raw object
/// and the size the user allocated (what runtime-sized arrays are measured
/// against).
pub struct Bound<'a, B> {
    pub raw: &'a B,
    pub size: u64,
}

impl<B> Clone for Bound<'_, B> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<B> Copy for Bound<'_, B> {}

impl<B: fmt::Debug> fmt::Debug for Bound<'_, B> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Bound").field("raw", self.raw).field("size", &self.size).finish()
    }
}

/// One command of a submission, already validated by the core (see the
/// contract on [`Device`]), with every object resolved to this device's own.
pub enum Command<'a, D: Device + ?Sized> {
    /// Run `kernel` over `groups` workgroups. `buffers` are the entry point's
    /// storage bindings in binding order ([`EntryInterface::storage_bindings`]);
    /// `params` are the bytes of its uniform block (empty when it has none).
    Dispatch {
        kernel: &'a D::Kernel,
        interface: &'a EntryInterface,
        buffers: Vec<Bound<'a, D::Buffer>>,
        params: &'a [u8],
        groups: [u32; 3],
    },
    /// Set `size` bytes (possibly 0) from `offset` to the 32-bit pattern `value`.
    Fill { buffer: Bound<'a, D::Buffer>, offset: u64, size: u64, value: u32 },
    /// Copy `size` bytes (possibly 0). `same_buffer`: source and destination
    /// are one allocation (the ranges are then disjoint).
    Copy {
        src: Bound<'a, D::Buffer>,
        src_offset: u64,
        dst: Bound<'a, D::Buffer>,
        dst_offset: u64,
        size: u64,
        same_buffer: bool,
    },
}

/// One device of one backend, as the core drives it.
///
/// # Safety
///
/// The contract has two sides.
///
/// **What the core guarantees before calling** (so a backend may rely on it
/// in its own `unsafe` blocks, and must not check it again):
/// - every buffer and kernel passed in was made by *this* `Device` value
///   ([`Device::alloc`], [`Device::build_kernel`] with a module from
///   [`Device::build_module`] of this device) and is alive for the whole call;
/// - [`Device::alloc`]: `bytes` is a non-zero multiple of 4 and at most
///   [`crate::Capabilities::max_buffer_bytes`];
/// - [`Device::write`] / [`Device::read`]: `[offset, offset + len)` lies
///   inside the buffer, offset and length are multiples of 4, and the
///   length is non-zero;
/// - [`Device::build_kernel`]: `interface` is the reflection of the entry
///   point in `family`; its workgroup size, invocation count and workgroup
///   memory are within the device's [`crate::Capabilities`], and it uses
///   `f32` atomics only where [`Device::float_atomics`] is not `Missing`;
/// - [`Device::submit`], for every command: ranges lie inside their buffers
///   and are 4-byte aligned; a copy's ranges do not overlap; a dispatch has
///   exactly one buffer per storage binding of its kernel's interface (in
///   binding order), each at least the binding's minimum size and a whole
///   number of runtime-array elements; the parameter block has the size of
///   the uniform binding (and at most [`Device::max_params_bytes`]); no
///   buffer is bound twice where one of the bindings is written; the grid
///   is within [`crate::Capabilities::max_workgroups`] on every axis (none
///   is 0) and `groups * workgroup_size` fits in a `u32` (WGSL's invocation
///   ids are 32-bit); the list is not empty; `timestamps` is only true where
///   [`crate::Capabilities::timestamps`] is;
/// - calls may come from several threads at once (the trait is `Sync`).
///
/// **What the implementation guarantees**:
/// - [`Device::alloc`] returns a buffer of at least `bytes` bytes;
/// - [`Device::submit`] runs the commands in order, each seeing every write
///   of the commands before it and of every earlier call (uploads included),
///   and returns only when the device has finished them (a later
///   [`Device::read`] sees their writes, and the caller may drop any object
///   the submission used);
/// - with `timestamps`, [`Device::submit`] returns exactly one entry per
///   command (`None` where that command could not be measured), in
///   nanoseconds of device time; without, an empty list;
/// - dropping a buffer or kernel after its device is sound (raw objects keep
///   whatever they need alive);
/// - nothing panics on anything a driver reports: it becomes an [`crate::Error`].
pub unsafe trait Device: Send + Sync + 'static {
    /// A device allocation.
    type Buffer: Send + Sync + fmt::Debug + 'static;
    /// What one kernel family specialised one way builds into, shared by its
    /// entry points (an OpenCL program, a wgpu shader module; `()` where the
    /// API builds per entry point).
    type Module: Send + Sync + 'static;
    /// One built entry point.
    type Kernel: Send + Sync + fmt::Debug + 'static;

    fn info(&self) -> &DeviceInfo;

    /// How the device runs `f32` atomic adds.
    fn float_atomics(&self) -> FloatAtomics;

    /// Largest parameter (uniform) block one dispatch may carry.
    fn max_params_bytes(&self) -> u64 {
        u64::MAX
    }

    /// `Err` when the device can no longer be used (lost, reset); checked by
    /// the core at the start of every call.
    fn check_usable(&self) -> Result<()> {
        Ok(())
    }

    /// Allocate device memory (contents unspecified).
    ///
    /// # Safety
    /// See the trait's contract.
    unsafe fn alloc(&self, bytes: u64) -> Result<Self::Buffer>;

    /// Copy host bytes into the buffer at `offset`, after all earlier work.
    ///
    /// # Safety
    /// See the trait's contract.
    unsafe fn write(&self, buffer: &Self::Buffer, offset: u64, data: &[u8]) -> Result<()>;

    /// Copy buffer bytes from `offset` into `out`, after all earlier work.
    ///
    /// # Safety
    /// See the trait's contract.
    unsafe fn read(&self, buffer: &Self::Buffer, offset: u64, out: &mut [u8]) -> Result<()>;

    /// Build what the entry points of `family` share on this device.
    ///
    /// # Safety
    /// See the trait's contract.
    unsafe fn build_module(&self, family: &CompiledFamily) -> Result<Self::Module>;

    /// Build the entry point `interface.entry` of `family` from `module`.
    ///
    /// # Safety
    /// See the trait's contract.
    unsafe fn build_kernel(
        &self,
        module: &Self::Module,
        family: &CompiledFamily,
        interface: &EntryInterface,
    ) -> Result<Self::Kernel>;

    /// Record `commands` into one submission, run them in order and wait.
    /// With `timestamps`, one device time per command.
    ///
    /// # Safety
    /// See the trait's contract.
    unsafe fn submit(&self, commands: &[Command<'_, Self>], timestamps: bool) -> Result<Vec<Option<u64>>>;
}

#[cfg(test)]
mod tests {
    use super::{FloatAtomics, FloatAtomicsPolicy};

    #[test]
    fn the_policy_is_read_strictly() {
        for (value, want) in [
            (None, FloatAtomicsPolicy::Auto),
            (Some(""), FloatAtomicsPolicy::Auto),
            (Some("auto"), FloatAtomicsPolicy::Auto),
            (Some(" Emulated "), FloatAtomicsPolicy::Emulated),
        ] {
            assert_eq!(FloatAtomicsPolicy::parse(value), Ok(want), "{value:?}");
        }
        let err = FloatAtomicsPolicy::parse(Some("emulate")).unwrap_err();
        assert!(err.contains("YAMATA_FLOAT_ATOMICS") && err.contains("emulated"), "{err}");
    }

    #[test]
    fn emulation_is_chosen_where_native_is_missing_or_declined() {
        use FloatAtomicsPolicy::{Auto, Emulated};
        assert_eq!(FloatAtomics::choose(true, Auto), FloatAtomics::Native);
        assert_eq!(FloatAtomics::choose(false, Auto), FloatAtomics::Emulated);
        assert_eq!(FloatAtomics::choose(true, Emulated), FloatAtomics::Emulated);
        assert_eq!(FloatAtomics::choose(false, Emulated), FloatAtomics::Emulated);
    }
}
