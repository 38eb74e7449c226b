//! Kernels: one compute pipeline per (family, entry, specialization).
//!
//! kernelgen parses, validates and specializes the family and reflects the
//! entry's interface; wgpu gets the original WGSL with the specialization
//! as pipeline constants, and an explicit bind group layout built from that
//! interface (so the layout is the one every backend launches against, not
//! wgpu's guess from the shader).

use std::any::Any;
use std::collections::HashMap;
use std::sync::PoisonError;

use yamata_compute::{Error, Kernel, KernelHandle, KernelSource, Result, Specialization};
use yamata_kernelgen::{BindingKind, EntryInterface};

use crate::device::WgpuDevice;
use crate::errors::{describe, ErrorScope};

/// What the compiler is called in `Error::Compile`.
const TARGET: &str = "WGSL (wgpu)";

/// The wgpu objects behind a `yamata_compute::Kernel`.
#[derive(Debug)]
pub struct WgpuKernel {
    pub(crate) pipeline: wgpu::ComputePipeline,
    pub(crate) layout: wgpu::BindGroupLayout,
    pub(crate) device_id: u64,
}

impl KernelHandle for WgpuKernel {
    fn as_any(&self) -> &dyn Any {
        self
    }
}

/// Cache key: f64 override values by bit pattern (they are not `Eq`).
#[derive(Clone, PartialEq, Eq, Hash)]
pub(crate) struct KernelKey {
    family: String,
    entry: String,
    spec: Vec<(String, u64)>,
}

impl KernelKey {
    fn new(source: &KernelSource, entry: &str, spec: &Specialization) -> Self {
        Self {
            family: source.family.to_string(),
            entry: entry.to_string(),
            spec: spec.iter().map(|(k, v)| (k.clone(), v.to_bits())).collect(),
        }
    }
}

/// Built kernels and shader modules of one device.
#[derive(Default)]
pub(crate) struct KernelCache {
    kernels: HashMap<KernelKey, Kernel>,
    /// One module per family: the WGSL does not depend on the specialization.
    modules: HashMap<String, wgpu::ShaderModule>,
}

impl WgpuDevice {
    pub(crate) fn own_kernel<'k>(&self, kernel: &'k Kernel) -> Result<&'k WgpuKernel> {
        let k = kernel.backend::<WgpuKernel>()?;
        if k.device_id != self.id {
            return Err(Error::ForeignObject("kernel"));
        }
        Ok(k)
    }

    pub(crate) fn build_kernel(
        &self,
        source: &KernelSource,
        entry: &str,
        spec: &Specialization,
    ) -> Result<Kernel> {
        self.lost.check()?;
        let key = KernelKey::new(source, entry, spec);
        if let Some(k) = self.cache().kernels.get(&key) {
            return Ok(k.clone());
        }
        let family = yamata_kernelgen::compile(source, spec)?;
        let interface = family.interface(entry)?;
        let name = format!("{}::{}", interface.family, interface.entry);
        if interface.uses_float_atomics
            && !self
                .device
                .features()
                .contains(wgpu::Features::SHADER_FLOAT32_ATOMIC)
        {
            return Err(Error::Unsupported {
                device: self.info.name.clone(),
                kernel: name,
                feature: "f32 atomics (wgpu SHADER_FLOAT32_ATOMIC)".into(),
            });
        }
        let compile_error = |log: String| Error::Compile {
            device: self.info.name.clone(),
            kernel: name.clone(),
            target: TARGET.into(),
            generated: family.wgsl().to_string(),
            log,
        };

        // wgpu 30 checks workgroup sizes against the limits only before
        // overrides are applied, and never checks workgroup memory, so a
        // specialization past the device's limits would reach the driver
        // (invalid usage there). Refuse it here, as a compiler would.
        if let Some(problem) = exceeds_limits(&interface, &self.info.caps) {
            return Err(compile_error(problem));
        }
        let module = self.module(source, family.wgsl()).map_err(&compile_error)?;
        let scope = ErrorScope::push(&self.device);
        let layout = self
            .device
            .create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                label: Some(&name),
                entries: &layout_entries(&interface),
            });
        let pipeline_layout = self
            .device
            .create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: Some(&name),
                bind_group_layouts: &[Some(&layout)],
                immediate_size: 0,
            });
        let constants: Vec<(&str, f64)> = family
            .specialization()
            .iter()
            .map(|(k, v)| (k.as_str(), *v))
            .collect();
        let pipeline = self
            .device
            .create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(&name),
                layout: Some(&pipeline_layout),
                module: &module,
                entry_point: Some(entry),
                compilation_options: wgpu::PipelineCompilationOptions {
                    constants: &constants,
                    // Every kernel writes workgroup memory before reading it;
                    // zeroing it costs up to 4x on some drivers (DESIGN.md §2).
                    zero_initialize_workgroup_memory: false,
                },
                cache: None,
            });
        if let Some(e) = scope.pop() {
            return Err(compile_error(format!(
                "building the bind group layout and compute pipeline: {}",
                describe(&e)
            )));
        }
        let handle = WgpuKernel {
            pipeline,
            layout,
            device_id: self.id,
        };
        let kernel = Kernel::from_handle(std::sync::Arc::new(handle), interface);
        // Another thread may have built the same kernel meanwhile; either is fine.
        Ok(self.cache().kernels.entry(key).or_insert(kernel).clone())
    }

    fn cache(&self) -> std::sync::MutexGuard<'_, KernelCache> {
        self.kernels.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// The family's shader module, created once. Errors are the compiler log.
    fn module(
        &self,
        source: &KernelSource,
        wgsl: &str,
    ) -> std::result::Result<wgpu::ShaderModule, String> {
        if let Some(m) = self.cache().modules.get(source.family) {
            return Ok(m.clone());
        }
        let scope = ErrorScope::push(&self.device);
        let module = self
            .device
            .create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some(source.family),
                source: wgpu::ShaderSource::Wgsl(wgsl.into()),
            });
        if let Some(e) = scope.pop() {
            return Err(format!("creating the shader module: {}", describe(&e)));
        }
        Ok(self
            .cache()
            .modules
            .entry(source.family.to_string())
            .or_insert(module)
            .clone())
    }
}

/// Why the entry point cannot run on a device with `caps`, if it cannot.
fn exceeds_limits(
    interface: &EntryInterface,
    caps: &yamata_compute::Capabilities,
) -> Option<String> {
    let size = interface.workgroup_size;
    if (0..3).any(|axis| size[axis] > caps.max_workgroup_size[axis]) {
        return Some(format!(
            "workgroup size {size:?} exceeds the device's per-axis limit {:?}",
            caps.max_workgroup_size
        ));
    }
    if interface.invocations() > caps.max_workgroup_invocations {
        return Some(format!(
            "workgroup size {size:?} is {} invocations; the device allows {}",
            interface.invocations(),
            caps.max_workgroup_invocations
        ));
    }
    if interface.workgroup_memory_bytes > caps.shared_memory_bytes {
        return Some(format!(
            "{} bytes of workgroup memory; the device has {}",
            interface.workgroup_memory_bytes, caps.shared_memory_bytes
        ));
    }
    None
}

/// The bind group layout of an entry point, from its reflected interface.
fn layout_entries(interface: &EntryInterface) -> Vec<wgpu::BindGroupLayoutEntry> {
    interface
        .bindings
        .iter()
        .map(|b| wgpu::BindGroupLayoutEntry {
            binding: b.binding,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty: wgpu::BindingType::Buffer {
                ty: match b.kind {
                    BindingKind::StorageRead => {
                        wgpu::BufferBindingType::Storage { read_only: true }
                    }
                    BindingKind::StorageReadWrite => {
                        wgpu::BufferBindingType::Storage { read_only: false }
                    }
                    BindingKind::Uniform => wgpu::BufferBindingType::Uniform,
                },
                has_dynamic_offset: false,
                min_binding_size: wgpu::BufferSize::new(b.min_size),
            },
            count: None,
        })
        .collect()
}
