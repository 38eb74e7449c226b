//! Kernels: kernelgen's SPIR-V -> shader module -> descriptor set layout
//! (from the reflected interface) -> pipeline layout -> compute pipeline.

use std::ffi::CString;
use std::fmt;
use std::sync::Arc;

use ash::vk;
use yamata_compute::kernelgen::CompiledFamily;
use yamata_compute::{EntryInterface, Error, Result};
use yamata_kernelgen::{BindingKind, SpirvOptions};

use crate::context::DeviceContext;
use crate::error::driver;

/// One built entry point; destroyed on drop (after every submission using
/// it was waited for).
pub struct VulkanKernel {
    pub(crate) ctx: Arc<DeviceContext>,
    pub(crate) set_layout: vk::DescriptorSetLayout,
    pub(crate) pipeline_layout: vk::PipelineLayout,
    pub(crate) pipeline: vk::Pipeline,
    shader: vk::ShaderModule,
}

impl VulkanKernel {
    /// Build the entry point `interface.entry` of `family` for the device
    /// (the core checked `interface` against the device's limits).
    pub(crate) fn build(
        ctx: &Arc<DeviceContext>,
        family: &CompiledFamily,
        interface: &EntryInterface,
    ) -> Result<Self> {
        let entry = interface.entry.as_str();
        let words = family.spirv(entry, SpirvOptions::default())?;
        let compile_error = |what: &str, result: vk::Result| {
            Error::Compile {
            device: ctx.name().into(),
            kernel: format!("{}::{entry}", family.family()),
            target: "SPIR-V 1.3 (Vulkan)".into(),
            generated: generated_description(family, entry, words.len()),
            log: format!("{what} failed: {result} (Vulkan drivers give no compiler log; run with YAMATA_VULKAN_VALIDATION=1 for the validation layer's view)"),
        }
        };

        let mut kernel = Self {
            ctx: Arc::clone(ctx),
            set_layout: vk::DescriptorSetLayout::null(),
            pipeline_layout: vk::PipelineLayout::null(),
            pipeline: vk::Pipeline::null(),
            shader: vk::ShaderModule::null(),
        };
        // From here on, an early return drops `kernel`, which destroys what
        // was created so far (null handles are skipped by Vulkan).
        let device = &ctx.device;
        let module_info = vk::ShaderModuleCreateInfo::default().code(&words);
        // SAFETY: `words` is SPIR-V naga validated and wrote; the info lives for the call.
        kernel.shader = unsafe { device.create_shader_module(&module_info, None) }
            .map_err(|e| compile_error("vkCreateShaderModule", e))?;

        let bindings: Vec<_> = interface
            .bindings
            .iter()
            .map(|b| {
                vk::DescriptorSetLayoutBinding::default()
                    .binding(b.binding)
                    .descriptor_type(descriptor_type(b.kind))
                    .descriptor_count(1)
                    .stage_flags(vk::ShaderStageFlags::COMPUTE)
            })
            .collect();
        let set_info = vk::DescriptorSetLayoutCreateInfo::default().bindings(&bindings);
        // SAFETY: valid device and create info.
        kernel.set_layout = unsafe { device.create_descriptor_set_layout(&set_info, None) }
            .map_err(|e| driver("vkCreateDescriptorSetLayout", e))?;

        let set_layouts = [kernel.set_layout];
        let layout_info = vk::PipelineLayoutCreateInfo::default().set_layouts(&set_layouts);
        // SAFETY: as above.
        kernel.pipeline_layout = unsafe { device.create_pipeline_layout(&layout_info, None) }
            .map_err(|e| driver("vkCreatePipelineLayout", e))?;

        let entry_name = CString::new(entry).map_err(|_| Error::InvalidLaunch {
            kernel: format!("{}::{entry}", family.family()),
            reason: "entry point name contains a NUL byte".into(),
        })?;
        let stage = vk::PipelineShaderStageCreateInfo::default()
            .stage(vk::ShaderStageFlags::COMPUTE)
            .module(kernel.shader)
            .name(&entry_name);
        let pipeline_info = [vk::ComputePipelineCreateInfo::default()
            .stage(stage)
            .layout(kernel.pipeline_layout)];
        // SAFETY: module and layout are valid and match (the layout was
        // made from the module's own reflected bindings).
        let pipelines = unsafe {
            device.create_compute_pipelines(vk::PipelineCache::null(), &pipeline_info, None)
        }
        .map_err(|(_, e)| compile_error("vkCreateComputePipelines", e))?;
        kernel.pipeline = pipelines.first().copied().unwrap_or_default();
        if kernel.pipeline == vk::Pipeline::null() {
            return Err(compile_error(
                "vkCreateComputePipelines",
                vk::Result::ERROR_UNKNOWN,
            ));
        }
        Ok(kernel)
    }
}

fn descriptor_type(kind: BindingKind) -> vk::DescriptorType {
    match kind {
        BindingKind::Uniform => vk::DescriptorType::UNIFORM_BUFFER,
        BindingKind::StorageRead | BindingKind::StorageReadWrite => {
            vk::DescriptorType::STORAGE_BUFFER
        }
    }
}

/// What the driver was given, for [`Error::Compile`]: the SPIR-V is binary,
/// so name it and carry the WGSL it came from.
fn generated_description(family: &CompiledFamily, entry: &str, words: usize) -> String {
    format!(
        "// SPIR-V 1.3, {words} words, entry `{entry}`, from kernels/{name}.wgsl with overrides {spec:?}\n\
         // (print it with `yamata kernels --emit spirv {name}`)\n{wgsl}",
        name = family.family(),
        spec = family.specialization(),
        wgsl = family.wgsl(),
    )
}

impl Drop for VulkanKernel {
    fn drop(&mut self) {
        let device = &self.ctx.device;
        // SAFETY: every submission using the pipeline has been waited for;
        // destroying null handles is a no-op.
        unsafe {
            device.destroy_pipeline(self.pipeline, None);
            device.destroy_pipeline_layout(self.pipeline_layout, None);
            device.destroy_descriptor_set_layout(self.set_layout, None);
            device.destroy_shader_module(self.shader, None);
        }
    }
}

impl fmt::Debug for VulkanKernel {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("VulkanKernel")
            .field("device", &self.ctx.name())
            .field("pipeline", &self.pipeline)
            .finish()
    }
}
