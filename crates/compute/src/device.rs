use std::any::Any;
use std::fmt;
use std::sync::Arc;

use yamata_kernelgen::{EntryInterface, KernelSource, Specialization};

use crate::core::DeviceId;
use crate::{Buffer, Result};

/// The backends yamata knows. Which of them are compiled in is a cargo
/// feature of the `yamata` facade; `Cpu` (the reference) is always there.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum BackendKind {
    Vulkan,
    Wgpu,
    OpenCl,
    Cpu,
}

impl BackendKind {
    pub const ALL: [BackendKind; 4] =
        [BackendKind::Vulkan, BackendKind::Wgpu, BackendKind::OpenCl, BackendKind::Cpu];

    /// The name used on the command line and in `YAMATA_BACKEND`.
    pub fn name(self) -> &'static str {
        match self {
            BackendKind::Vulkan => "vulkan",
            BackendKind::Wgpu => "wgpu",
            BackendKind::OpenCl => "opencl",
            BackendKind::Cpu => "cpu",
        }
    }
}

impl fmt::Display for BackendKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for BackendKind {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        BackendKind::ALL
            .into_iter()
            .find(|b| b.name().eq_ignore_ascii_case(s))
            .ok_or_else(|| format!("unknown backend `{s}` (expected vulkan, wgpu, opencl or cpu)"))
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DeviceType {
    DiscreteGpu,
    IntegratedGpu,
    VirtualGpu,
    Cpu,
    Other,
}

impl fmt::Display for DeviceType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            DeviceType::DiscreteGpu => "discrete-gpu",
            DeviceType::IntegratedGpu => "integrated-gpu",
            DeviceType::VirtualGpu => "virtual-gpu",
            DeviceType::Cpu => "cpu",
            DeviceType::Other => "other",
        })
    }
}

/// What a device can do, as far as kernels and their launches care.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Capabilities {
    /// Subgroup (warp/wave) width; `None` where the API does not expose subgroups.
    pub subgroup_size: Option<u32>,
    /// Most invocations in one workgroup.
    pub max_workgroup_invocations: u32,
    /// Most invocations along each workgroup axis.
    pub max_workgroup_size: [u32; 3],
    /// Most workgroups along each dispatch axis.
    pub max_workgroups: [u32; 3],
    /// Bytes of workgroup (shared / local) memory per workgroup.
    pub shared_memory_bytes: u64,
    /// Largest single buffer, bytes.
    pub max_buffer_bytes: u64,
    /// Native `atomicAdd` on f32 in storage buffers (what the device has;
    /// [`Device::float_atomics`] says what its kernels use).
    pub float_atomics: bool,
    /// f16 arithmetic in kernels.
    pub f16: bool,
    /// Cooperative matrix (VK_KHR_cooperative_matrix or equivalent).
    pub cooperative_matrix: bool,
    /// Per-dispatch device timestamps.
    pub timestamps: bool,
}

/// One device of one backend.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct DeviceInfo {
    pub backend: BackendKind,
    pub name: String,
    pub device_type: DeviceType,
    /// Driver / platform and version, as the API reports it.
    pub driver: String,
    pub caps: Capabilities,
}

impl DeviceInfo {
    /// The most loop iterations one invocation may run, where the driver
    /// caps them: llvmpipe (lavapipe, under Vulkan and wgpu) ends every loop
    /// of an invocation once all its loops together have run 65535
    /// iterations (Mesa's `LP_MAX_TGSI_LOOP_ITERATIONS`, a guard against
    /// hangs), silently, so a kernel that loops longer computes a prefix of
    /// its work. `None`: no cap is known.
    pub fn max_loop_iterations(&self) -> Option<u64> {
        self.is_llvmpipe().then_some(65535)
    }

    /// Mesa's llvmpipe (lavapipe), under Vulkan or wgpu: a CPU driver that
    /// runs a workgroup's invocations 8 lanes at a time, where every buffer
    /// access is a per-lane gather or scatter, unlike PoCL's vectorised
    /// loads. Known by the device's name (lavapipe reports "llvmpipe
    /// (LLVM ...)"); the shapes chosen from it are measured on Mesa 22.3.
    pub fn is_llvmpipe(&self) -> bool {
        matches!(self.backend, BackendKind::Vulkan | BackendKind::Wgpu) && self.name.contains("llvmpipe")
    }
}

/// A backend's raw kernel behind a [`Kernel`], as the core wraps it. Private
/// to this crate: only [`crate::core::CoreDevice`] builds kernels (stamped
/// with its id) and unwraps them.
pub(crate) trait KernelHandle: Any + Send + Sync + fmt::Debug {
    fn as_any(&self) -> &dyn Any;
}

/// One entry point of a kernel family, built for one device.
#[derive(Clone, Debug)]
pub struct Kernel {
    handle: Arc<dyn KernelHandle>,
    interface: Arc<EntryInterface>,
    /// The core device that built it.
    owner: DeviceId,
}

impl Kernel {
    /// A kernel built by the core device `owner`.
    pub(crate) fn owned(owner: DeviceId, handle: Arc<dyn KernelHandle>, interface: EntryInterface) -> Self {
        Self { handle, interface: Arc::new(interface), owner }
    }
    pub(crate) fn owner(&self) -> DeviceId {
        self.owner
    }
    pub(crate) fn handle(&self) -> &dyn KernelHandle {
        &*self.handle
    }
    /// The same built kernel (identity: what a cache hit returns).
    pub fn same(&self, other: &Kernel) -> bool {
        Arc::ptr_eq(&self.handle, &other.handle)
    }
    pub fn interface(&self) -> &EntryInterface {
        &self.interface
    }
    /// `family::entry`, for messages.
    pub fn name(&self) -> String {
        format!("{}::{}", self.interface.family, self.interface.entry)
    }
    pub fn workgroup_size(&self) -> [u32; 3] {
        self.interface.workgroup_size
    }
}

/// One unit of work in a submission.
#[derive(Clone, Copy, Debug)]
pub enum Command<'a> {
    /// Run `kernel` over `groups` workgroups. `buffers` are the kernel's
    /// storage bindings in binding order; `params` are the bytes of its
    /// uniform block (empty if it has none).
    Dispatch { kernel: &'a Kernel, buffers: &'a [&'a Buffer], params: &'a [u8], groups: [u32; 3] },
    /// Set `size` bytes from `offset` to the 32-bit pattern `value`.
    Fill { buffer: &'a Buffer, offset: u64, size: u64, value: u32 },
    /// Copy `size` bytes.
    Copy { src: &'a Buffer, src_offset: u64, dst: &'a Buffer, dst_offset: u64, size: u64 },
}

/// How to run a submission.
#[derive(Clone, Copy, Debug, Default)]
pub struct SubmitOptions {
    /// Measure each command's device time (where [`Capabilities::timestamps`]).
    pub timestamps: bool,
}

/// What a submission reports.
#[derive(Clone, Debug, Default)]
pub struct SubmitReport {
    /// Per command, its device time in nanoseconds, when timestamps were
    /// asked for and the device has them.
    pub command_ns: Vec<Option<u64>>,
}

/// One device of one backend: the whole API a kernel user needs.
///
/// Every method is synchronous from the host's view: [`Device::submit`]
/// returns when the device has finished, and reads see all prior work.
/// Every backend's device is a [`crate::CoreDevice`] over its
/// [`crate::hal::Device`]: buffers and kernels are only made by the core.
pub trait Device: Send + Sync {
    fn info(&self) -> &DeviceInfo;

    /// How this device's kernels do `atomicAdd` on `f32`: natively, or as a
    /// compare-exchange loop (no float atomics on the device, or
    /// [`crate::FloatAtomicsPolicy::Emulated`]).
    fn float_atomics(&self) -> crate::FloatAtomics;

    /// Allocate `bytes` (a non-zero multiple of 4) of device memory.
    fn alloc(&self, bytes: u64) -> Result<Buffer>;

    /// Copy host bytes into the buffer at `offset`.
    fn write(&self, buffer: &Buffer, offset: u64, data: &[u8]) -> Result<()>;

    /// Copy buffer bytes from `offset` into `out`.
    fn read(&self, buffer: &Buffer, offset: u64, out: &mut [u8]) -> Result<()>;

    /// Build `entry` of a kernel family with the given override values.
    /// Backends cache builds, so asking again is cheap.
    fn kernel(&self, source: &KernelSource, entry: &str, spec: &Specialization) -> Result<Kernel>;

    /// Record `commands` into one submission, run them in order (each one
    /// sees the writes of those before it) and wait for the device.
    fn submit(&self, commands: &[Command<'_>], options: SubmitOptions) -> Result<SubmitReport>;

    /// What this device has been asked to do so far (submissions, commands,
    /// host reads and writes); zeros for a device that does not count.
    fn traffic(&self) -> crate::core::traffic::Traffic {
        crate::core::traffic::Traffic::default()
    }
}

impl fmt::Debug for dyn Device {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let i = self.info();
        write!(f, "{} device `{}`", i.backend, i.name)
    }
}
