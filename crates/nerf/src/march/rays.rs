//! `generate_rays` of `kernels/ray_march.wgsl`: one ray per work item, from
//! a random (training) or sequential (rendering) packed pixel index. A
//! split with masks uploads the list of its kept pixels once, and its
//! random rays are drawn from that list (the kernel's mode 2), so a masked
//! pixel is never a training target and the draw stays uniform over the
//! kept ones; a split without masks draws as it always did (mode 0).

use yamata_compute::{Buffer, Device, Recording, Result, Specialization, TypedBuffer};
use yamata_kernels::ray_march::{GenerateRays, LENS_FISHEYE, LENS_RADIAL_TANGENTIAL};
use yamata_kernels::{ArrayView, EntryPoint, TypedKernel};

use super::{DeviceCamera, Ray, RayGenParams};
use crate::dataset::{Camera, Dataset, Distortion};

/// One split's cameras and pixels on the device.
pub struct Views {
    pub cameras: TypedBuffer<DeviceCamera>,
    /// RGBA8 per pixel (r in the low byte), image-major.
    pub pixels: TypedBuffer<u32>,
    pub n_images: u32,
    pub width: u32,
    pub height: u32,
    /// Kept pixels, `image * width * height + pixel` each, when some image
    /// has a mask (one unused word otherwise: a binding cannot be empty).
    pub kept: TypedBuffer<u32>,
    /// Entries of `kept`; `None` without masks.
    pub n_kept: Option<u32>,
}

/// The device layout of a camera.
pub fn device_camera(c: &Camera) -> DeviceCamera {
    DeviceCamera {
        c2w: c.c2w,
        intrinsics: [c.fx, c.fy, c.cx, c.cy],
        distortion: c.distortion.coefficients(),
        lens: [lens_id(&c.distortion), 0, 0, 0],
    }
}

/// The ray kernel's id of a lens model (`Camera.lens.x`).
pub fn lens_id(d: &Distortion) -> u32 {
    if d.is_fisheye() {
        LENS_FISHEYE
    } else {
        LENS_RADIAL_TANGENTIAL
    }
}


impl Views {
    pub fn upload(device: &dyn Device, ds: &Dataset) -> Result<Views> {
        let cameras: Vec<DeviceCamera> = ds.cameras.iter().map(device_camera).collect();
        let mut pixels = Vec::with_capacity(ds.images.len() * (ds.width * ds.height) as usize);
        for img in &ds.images {
            pixels.extend((0..img.pixel_count()).map(|i| img.rgba8_word(i)));
        }
        let (kept, n_kept) = if ds.images.iter().any(|img| img.mask.is_some()) {
            let area = ds.width as usize * ds.height as usize;
            let ids: Vec<u32> = ds
                .images
                .iter()
                .enumerate()
                .flat_map(|(i, img)| (0..img.pixel_count()).filter(|&p| img.kept(p)).map(move |p| (i * area + p) as u32))
                .collect();
            if ids.is_empty() {
                return Err(yamata_compute::Error::InvalidLaunch {
                    kernel: "generate_rays".into(),
                    reason: "the masks of this split exclude every pixel: no ray to train on".into(),
                });
            }
            let n = ids.len() as u32;
            (TypedBuffer::from_slice(device, &ids)?, Some(n))
        } else {
            (TypedBuffer::zeroed(device, 1)?, None)
        };
        Ok(Views {
            cameras: TypedBuffer::from_slice(device, &cameras)?,
            pixels: TypedBuffer::from_slice(device, &pixels)?,
            n_images: ds.images.len() as u32,
            width: ds.width,
            height: ds.height,
            kept,
            n_kept,
        })
    }

    /// Cameras only (rendering a camera path: no ground truth).
    pub fn cameras_only(device: &dyn Device, cameras: &[Camera], width: u32, height: u32) -> Result<Views> {
        let cams: Vec<DeviceCamera> = cameras.iter().map(device_camera).collect();
        let n = (width * height) as usize * cameras.len();
        Ok(Views {
            cameras: TypedBuffer::from_slice(device, &cams)?,
            pixels: TypedBuffer::zeroed(device, n.max(1))?,
            n_images: cameras.len() as u32,
            width,
            height,
            kept: TypedBuffer::zeroed(device, 1)?,
            n_kept: None,
        })
    }

    pub fn pixels_per_image(&self) -> u32 {
        self.width * self.height
    }
}

/// Which rays to make.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RaySource {
    /// Random pixels over all images (only kept ones where the views have
    /// masks), jittered inside the pixel; a hash of `seed` and the ray's
    /// index picks them (a new seed each step).
    Random { seed: u32 },
    /// The same random pixels as `Random` with this seed, each through its
    /// center: an evaluation's random pixels (the PSNR curve's), whose
    /// target is then the colour of the very point the ray sees, as in a
    /// whole-view evaluation. A jittered ray against its pixel's colour
    /// adds the pixel's own variation to the error, which no field can
    /// train away (crates/nerf/src/run/curve.rs).
    RandomCenters { seed: u32 },
    /// The pixels of image `image` in order, through their centers.
    Image { image: u32 },
}

/// The background the targets are composited on (and the renderer adds).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RayBackground {
    Fixed([f32; 3]),
    /// A uniform random color per ray (drawn from the ray's hash).
    Random,
}

pub struct RayGenerator {
    kernel: TypedKernel<GenerateRays<'static>>,
}

/// Output buffers, one entry per ray. Untyped, as the field's batch hands
/// them out; [`RayGenerator::record`] reads them as the elements named here.
pub struct RayBuffers<'a> {
    /// [`Ray`] per ray.
    pub rays: &'a Buffer,
    /// rgb per ray.
    pub targets: &'a Buffer,
    /// rgb per ray.
    pub background: &'a Buffer,
}

impl RayGenerator {
    pub fn new(device: &dyn Device) -> Result<Self> {
        Ok(Self { kernel: GenerateRays::kernel(device, &Specialization::new())? })
    }

    #[allow(clippy::too_many_arguments)]
    pub fn record<'a>(
        &'a self,
        rec: &mut Recording<'a>,
        device: &dyn Device,
        views: &'a Views,
        source: RaySource,
        background: RayBackground,
        ndc: bool,
        first: u32,
        n_rays: u32,
        out: RayBuffers<'a>,
    ) {
        // Rays first..first + n_rays of the source (a batch in chunks).
        let random_mode = if views.n_kept.is_some() { 2 } else { 0 };
        let (mode, image, seed, pixel_centers) = match source {
            RaySource::Random { seed } => (random_mode, 0, seed, 0),
            RaySource::RandomCenters { seed } => (random_mode, 0, seed, 1),
            RaySource::Image { image } => (1, image, 0, 0),
        };
        let (bg_mode, bg) = match background {
            RayBackground::Fixed(c) => (0, c),
            RayBackground::Random => (1, [0.0; 3]),
        };
        let params = RayGenParams {
            n_rays,
            mode,
            image,
            first_pixel: first,
            n_images: views.n_images,
            width: views.width,
            height: views.height,
            seed,
            bg_mode,
            bg_r: bg[0],
            bg_g: bg[1],
            bg_b: bg[2],
            ndc: u32::from(ndc),
            near: 0.0,
            far: 1.0e10,
            n_kept: views.n_kept.unwrap_or(0),
            pixel_centers,
        };
        let bindings = GenerateRays {
            gen_cameras: &views.cameras,
            gen_pixels: &views.pixels,
            gen_rays: ArrayView::<Ray>::assume(out.rays),
            gen_targets: ArrayView::<f32>::assume(out.targets),
            gen_background: ArrayView::<f32>::assume(out.background),
            gen_kept: &views.kept,
        };
        self.kernel.dispatch_items(rec, device, &bindings, &params, u64::from(n_rays));
    }
}
