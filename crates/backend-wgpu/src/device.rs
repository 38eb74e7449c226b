//! `WgpuDevice`: one wgpu adapter opened as a `yamata_compute::Device`.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;

use yamata_compute::{
    Buffer, Command, Device, DeviceInfo, Kernel, KernelSource, Result, Specialization,
    SubmitOptions, SubmitReport,
};

use crate::errors::LostState;
use crate::kernel::KernelCache;

/// Distinguishes devices, so objects of one are refused by another.
static NEXT_DEVICE_ID: AtomicU64 = AtomicU64::new(1);

pub struct WgpuDevice {
    pub(crate) id: u64,
    pub(crate) info: DeviceInfo,
    pub(crate) device: wgpu::Device,
    pub(crate) queue: wgpu::Queue,
    pub(crate) lost: LostState,
    pub(crate) kernels: Mutex<KernelCache>,
}

impl WgpuDevice {
    pub(crate) fn new(device: wgpu::Device, queue: wgpu::Queue, info: DeviceInfo) -> Self {
        let lost = LostState::watch(&device, &info.name);
        Self {
            id: NEXT_DEVICE_ID.fetch_add(1, Ordering::Relaxed),
            info,
            device,
            queue,
            lost,
            kernels: Mutex::default(),
        }
    }

    /// The wgpu device, for code that needs wgpu itself (e.g. benches).
    pub fn wgpu_device(&self) -> &wgpu::Device {
        &self.device
    }
}

impl std::fmt::Debug for WgpuDevice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "wgpu device `{}` ({})", self.info.name, self.info.driver)
    }
}

impl Device for WgpuDevice {
    fn info(&self) -> &DeviceInfo {
        &self.info
    }

    fn alloc(&self, bytes: u64) -> Result<Buffer> {
        self.alloc_buffer(bytes)
    }

    fn write(&self, buffer: &Buffer, offset: u64, data: &[u8]) -> Result<()> {
        self.write_buffer(buffer, offset, data)
    }

    fn read(&self, buffer: &Buffer, offset: u64, out: &mut [u8]) -> Result<()> {
        self.read_buffer(buffer, offset, out)
    }

    fn kernel(&self, source: &KernelSource, entry: &str, spec: &Specialization) -> Result<Kernel> {
        self.build_kernel(source, entry, spec)
    }

    fn submit(&self, commands: &[Command<'_>], options: SubmitOptions) -> Result<SubmitReport> {
        self.submit_commands(commands, options)
    }
}
