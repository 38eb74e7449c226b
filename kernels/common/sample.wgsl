// common/sample: one sample along a ray as the marcher writes it and the
// compositor reads it (24 bytes, six f32: the same layout in WGSL, OpenCL C
// and the host's #[repr(C)] `Sample` in crates/compute/src/ops/volume_render.rs).
// ray_march writes delta and t (march_write), then sigma and rgb
// (pack_samples); volume_render composites them (NeRF eq. 3).

struct Sample {
    // Density at the sample (>= 0).
    sigma: f32,
    // Color at the sample.
    r: f32,
    g: f32,
    b: f32,
    // Length of the segment the sample stands for.
    delta: f32,
    // Distance of the sample along the ray.
    t: f32,
}
