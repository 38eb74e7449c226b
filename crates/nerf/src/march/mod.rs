//! From pixels to the samples the network sees (instant-ngp, Mueller et al.
//! 2022, section 5.3 and appendix E): rays generated on the device from
//! packed pixel indices ([`rays`]), marched through the occupancy grid
//! ([`occupancy`]) so empty space never reaches the network, and compacted
//! by a prefix scan ([`marcher`]).

pub mod marcher;
pub mod occupancy;
pub mod rays;

pub use marcher::{Counting, GridView, MarchSettings, Marched, Marcher};
pub use occupancy::{OccupancyGrid, OccupancySettings};
pub use rays::{RayBackground, RayBuffers, RayGenerator, RaySource, Views};
pub use yamata_kernels::ray_march::{Camera as DeviceCamera, CountParams, MarchParams, Ray, RayGenParams, TruncateParams};

use crate::dataset::Dataset;

/// The axis-aligned box the scene lives in, in world coordinates: the hash
/// grid's unit cube and the occupancy grid cover exactly this box.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SceneBox {
    pub min: [f32; 3],
    pub max: [f32; 3],
}

impl SceneBox {
    /// instant-ngp's box: its unit cube [0, 1]^3 grown to `aabb_scale`
    /// around 0.5, mapped back to the dataset's world coordinates through
    /// `ngp = world * scale + offset`. instant-ngp's loader
    /// (`nerf_matrix_to_ngp`) adds the offset *before* it cycles the axes
    /// (world x, y, z -> ngp z, x, y), so world axis `a` takes `offset[a]`;
    /// the cube is the same on every ngp axis, so the cycle does not move
    /// it. NeRF-synthetic scenes use the defaults (scale 0.33, offset 0.5):
    /// the box [-1.515, 1.515]^3.
    pub fn of_dataset(ds: &Dataset) -> SceneBox {
        let half = 0.5 * ds.aabb_scale;
        let off = ds.offset;
        let mut b = SceneBox { min: [0.0; 3], max: [0.0; 3] };
        for ((lo, hi), o) in b.min.iter_mut().zip(b.max.iter_mut()).zip(off) {
            *lo = (0.5 - half - o) / ds.scale;
            *hi = (0.5 + half - o) / ds.scale;
        }
        b
    }

    /// NDC space for forward-facing scenes: x, y in [-1, 1], z in [-1, 1].
    pub fn ndc() -> SceneBox {
        SceneBox { min: [-1.0; 3], max: [1.0; 3] }
    }

    pub fn diagonal(&self) -> f32 {
        (0..3).map(|a| (self.max[a] - self.min[a]).powi(2)).sum::<f32>().sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dataset(aabb_scale: f32, scale: f32, offset: [f32; 3]) -> Dataset {
        Dataset { width: 1, height: 1, images: Vec::new(), cameras: Vec::new(), aabb_scale, scale, offset }
    }

    #[test]
    fn scene_box_is_instant_ngps_unit_cube_in_world_coordinates() {
        // NeRF-synthetic defaults: [-1.5/0.99, 1.5/0.99]^3.
        let b = SceneBox::of_dataset(&dataset(1.0, 0.33, [0.5; 3]));
        for a in 0..3 {
            assert!((b.min[a] + 0.5 / 0.33).abs() < 1e-6 && (b.max[a] - 0.5 / 0.33).abs() < 1e-6, "{b:?}");
        }
        // aabb_scale grows the box around the center; world axis a takes
        // offset[a] (added before instant-ngp's axis cycle).
        let b = SceneBox::of_dataset(&dataset(4.0, 1.0, [0.5, 0.6, 0.7]));
        assert_eq!(b.min, [0.5 - 2.0 - 0.5, 0.5 - 2.0 - 0.6, 0.5 - 2.0 - 0.7]);
        assert_eq!(b.max, [0.5 + 2.0 - 0.5, 0.5 + 2.0 - 0.6, 0.5 + 2.0 - 0.7]);
        assert!((SceneBox::ndc().diagonal() - 12f32.sqrt()).abs() < 1e-6);
    }

    #[test]
    fn march_steps_follow_the_box_and_the_scale() {
        let b = SceneBox { min: [0.0; 3], max: [1.0; 3] };
        let m = MarchSettings::for_scene(b, 1.0, 1024.0);
        assert!((m.min_step - 3f32.sqrt() / 1024.0).abs() < 1e-9);
        assert_eq!(m.cone_angle, 0.0);
        assert_eq!(MarchSettings::for_scene(b, 1.0, 256.0).grid_step, m.min_step, "the grid's unit ignores the march step");
        let big = MarchSettings::for_scene(b, 8.0, 1024.0);
        assert_eq!(big.cone_angle, 1.0 / 256.0);
        assert!(big.max_step > big.min_step);
        assert!((big.grid_step - 3f32.sqrt() / 8192.0).abs() < 1e-9, "instant-ngp's unit for an 8x box");
    }
}
