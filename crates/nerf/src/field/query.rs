//! Points through the field without rays: the density (and the colour seen
//! along a direction) at arbitrary points of the unit cube, in chunks of the
//! network's batch. What exports need: a density lattice for marching cubes,
//! a colour per mesh vertex.

use yamata_compute::Recording;

use super::Field;
use crate::model::network::NetworkBatch;
use crate::train::Result;

impl Field {
    /// Points per chunk: the network's batch, bounded by the marcher's
    /// per-sample buffers that carry the points.
    fn query_chunk(&self) -> usize {
        (self.network.max_batch().min(self.max_samples()) as usize).max(1)
    }

    /// sigma at `positions` (xyz per point, in the unit cube the scene box
    /// maps to), in 1 / world units, as the compositor reads it.
    pub fn density_at(&self, positions: &[f32]) -> Result<Vec<f32>> {
        let dev = self.device.as_ref();
        let n = positions.len() / 3;
        let mut sigma = vec![0f32; n];
        let chunk = self.query_chunk();
        for (c, out) in sigma.chunks_mut(chunk).enumerate() {
            let p = &positions[3 * c * chunk..3 * (c * chunk + out.len())];
            dev.write(self.marcher.positions.buffer(), 0, bytemuck::cast_slice(p))?;
            let mut rec = Recording::new();
            self.network.record_density(&mut rec, dev, self.marcher.positions.buffer(), out.len() as u32, self.batch.sigma.buffer())?;
            rec.submit(dev, Default::default())?;
            dev.read(self.batch.sigma.buffer(), 0, bytemuck::cast_slice_mut(out))?;
        }
        Ok(sigma)
    }

    /// sigma (one per point) and rgb (three per point, in [0, 1]) at
    /// `positions` seen along the unit `directions` (the direction a camera
    /// ray travels, as the colour network is trained on).
    pub fn radiance_at(&self, positions: &[f32], directions: &[f32]) -> Result<(Vec<f32>, Vec<f32>)> {
        let dev = self.device.as_ref();
        let n = positions.len() / 3;
        if directions.len() != positions.len() {
            return Err(crate::error::RunError::Invalid(format!(
                "radiance_at: {} direction values for {} position values",
                directions.len(),
                positions.len()
            )));
        }
        let (mut sigma, mut rgb) = (vec![0f32; n], vec![0f32; 3 * n]);
        let chunk = self.query_chunk();
        for (c, (s_out, c_out)) in sigma.chunks_mut(chunk).zip(rgb.chunks_mut(3 * chunk)).enumerate() {
            let range = 3 * c * chunk..3 * (c * chunk + s_out.len());
            dev.write(self.marcher.positions.buffer(), 0, bytemuck::cast_slice(&positions[range.clone()]))?;
            dev.write(self.marcher.directions.buffer(), 0, bytemuck::cast_slice(&directions[range]))?;
            let mut rec = Recording::new();
            let batch = NetworkBatch {
                positions: self.marcher.positions.buffer(),
                directions: self.marcher.directions.buffer(),
                n: s_out.len() as u32,
                sigma: self.batch.sigma.buffer(),
                rgb: self.batch.rgb.buffer(),
                reuse: None,
            };
            self.network.record_inference(&mut rec, dev, batch)?;
            rec.submit(dev, Default::default())?;
            dev.read(self.batch.sigma.buffer(), 0, bytemuck::cast_slice_mut(s_out))?;
            dev.read(self.batch.rgb.buffer(), 0, bytemuck::cast_slice_mut(c_out))?;
        }
        Ok((sigma, rgb))
    }

    /// World point -> the unit cube of the scene box.
    pub fn to_unit(&self, world: [f32; 3]) -> [f32; 3] {
        let b = &self.scene;
        [0, 1, 2].map(|a| (world[a] - b.min[a]) / (b.max[a] - b.min[a]))
    }

    /// Unit-cube point -> world.
    pub fn to_world(&self, unit: [f32; 3]) -> [f32; 3] {
        let b = &self.scene;
        [0, 1, 2].map(|a| b.min[a] + unit[a] * (b.max[a] - b.min[a]))
    }
}
