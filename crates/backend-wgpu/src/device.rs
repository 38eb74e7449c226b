//! `WgpuHal`: one wgpu adapter opened as a [`hal::Device`]; users get it
//! as a [`WgpuDevice`], its [`CoreDevice`], which validates every call first.

use yamata_compute::hal::{self, FloatAtomics, FloatAtomicsPolicy};
use yamata_compute::kernelgen::CompiledFamily;
use yamata_compute::{CoreDevice, DeviceInfo, EntryInterface, Result};

use crate::buffer::WgpuBuffer;
use crate::errors::LostState;
use crate::kernel::{WgpuKernel, WgpuModule};

/// A wgpu device as users see it.
pub type WgpuDevice = CoreDevice<WgpuHal>;

/// One wgpu device as the core drives it.
pub struct WgpuHal {
    pub(crate) info: DeviceInfo,
    pub(crate) device: wgpu::Device,
    pub(crate) queue: wgpu::Queue,
    pub(crate) lost: LostState,
    /// Native where the device was granted SHADER_FLOAT32_ATOMIC and the
    /// policy allows it; kernelgen's compare-exchange loops otherwise.
    pub(crate) float_atomics: FloatAtomics,
}

impl WgpuHal {
    pub(crate) fn new(device: wgpu::Device, queue: wgpu::Queue, info: DeviceInfo, policy: FloatAtomicsPolicy) -> Self {
        let lost = LostState::watch(&device, &info.name);
        let native = device.features().contains(wgpu::Features::SHADER_FLOAT32_ATOMIC);
        Self { info, device, queue, lost, float_atomics: FloatAtomics::choose(native, policy) }
    }

    /// The wgpu device, for code that needs wgpu itself (e.g. benches).
    pub fn wgpu_device(&self) -> &wgpu::Device {
        &self.device
    }
}

impl std::fmt::Debug for WgpuHal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "wgpu device `{}` ({})", self.info.name, self.info.driver)
    }
}

// SAFETY: buffers are created with exactly the size asked for; every call
// submits to the one queue and waits for its submission (wgpu orders
// submissions and inserts the barriers between passes and copies); with
// timestamps, `submit` returns one entry per command; wgpu objects are
// reference counted, so buffers and kernels outlive the device soundly;
// wgpu's errors are caught by error scopes and its poll panics by `wait`.
unsafe impl hal::Device for WgpuHal {
    type Buffer = WgpuBuffer;
    /// The family's shader module (the WGSL, or its float-atomic lowering
    /// where the device emulates them), with the pipeline constants its
    /// pipelines are created with.
    type Module = WgpuModule;
    type Kernel = WgpuKernel;

    fn info(&self) -> &DeviceInfo {
        &self.info
    }

    fn float_atomics(&self) -> FloatAtomics {
        self.float_atomics
    }

    fn max_params_bytes(&self) -> u64 {
        self.device.limits().max_uniform_buffer_binding_size
    }

    fn check_usable(&self) -> Result<()> {
        self.lost.check()
    }

    unsafe fn alloc(&self, bytes: u64) -> Result<WgpuBuffer> {
        self.alloc_buffer(bytes)
    }

    unsafe fn write(&self, buffer: &WgpuBuffer, offset: u64, data: &[u8]) -> Result<()> {
        self.write_buffer(buffer, offset, data)
    }

    unsafe fn read(&self, buffer: &WgpuBuffer, offset: u64, out: &mut [u8]) -> Result<()> {
        self.read_buffer(buffer, offset, out)
    }

    unsafe fn build_module(&self, family: &CompiledFamily) -> Result<WgpuModule> {
        if self.float_atomics == FloatAtomics::Emulated {
            self.shader_module(&family.lower_float_atomics()?)
        } else {
            self.shader_module(family)
        }
    }

    unsafe fn build_kernel(
        &self,
        module: &WgpuModule,
        family: &CompiledFamily,
        interface: &EntryInterface,
    ) -> Result<WgpuKernel> {
        self.pipeline(module, family, interface)
    }

    unsafe fn submit(
        &self,
        commands: &[hal::Command<'_, Self>],
        timestamps: bool,
    ) -> Result<Vec<Option<u64>>> {
        self.submit_commands(commands, timestamps)
    }
}
