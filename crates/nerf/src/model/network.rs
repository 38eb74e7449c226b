//! The instant-NGP radiance network, composed from the components
//! (Mueller et al. 2022, section 5.4; docs/design.md, "The NeRF"):
//!
//! ```text
//! position (unit cube) -> hash grid (L*F = 32) -> density MLP (32 -> 64 -> 16) = d
//! sigma = trunc_exp(d_0)
//! direction -> SH degree 4 (16) ; [SH | d] (32) -> color MLP (32 -> 64 -> 64 -> 3, sigmoid) = rgb
//! ```
//!
//! Training keeps every intermediate on the device (the MLPs' records, the
//! encodings, the glue's inputs) and the backward runs the chain in reverse:
//! dL/drgb -> color MLP -> dL/d[SH | d] -> glue (+ dL/dsigma via trunc_exp)
//! -> density MLP -> dL/dencoding -> hash grid table gradient. Nothing
//! round-trips through the host; a whole step is one recording.
//!
//! Configured with instant-ngp's NeRF JSON layout:
//! `{"encoding": {HashGrid}, "network": {density MLP}, "dir_encoding":
//! {SphericalHarmonics}, "rgb_network": {color MLP}}`; the MLPs' input and
//! output widths follow from the composition and may be left out.

use serde::Deserialize;
use serde_json::{json, Value};
use yamata_compute::{Buffer, Device, Recording, Specialization, TypedBuffer};
use yamata_kernels::network::{Backward as GlueBackward, Forward as GlueForward, GlueParams};
use yamata_kernels::{ArrayView, EntryPoint, TypedKernel};

use super::adam::{AdamConfig, ParamGroup};
use super::config::{self, ConfigError};
use super::error::{Component, ModelError};
use super::hash_grid::{EncodingReuse, HashGrid, HashGridConfig};
use super::loss::LossConfig;
use super::mlp::{Mlp, MlpConfig, OutputActivation};
use super::spherical_harmonics::{ShConfig, SphericalHarmonics};

/// Width of the density MLP's output (sigma's logit + 15 geometry features).
pub const DENSITY_OUTPUT_WIDTH: u32 = 16;

type Result<T> = std::result::Result<T, ModelError>;

/// The four components' configs.
#[derive(Clone, Debug, PartialEq)]
pub struct NetworkConfig {
    pub encoding: HashGridConfig,
    pub dir_encoding: ShConfig,
    pub density: MlpConfig,
    pub color: MlpConfig,
}

impl NetworkConfig {
    /// instant-ngp's NeRF network for a scene of the given `aabb_scale`.
    pub fn instant_ngp(aabb_scale: f64) -> Self {
        let encoding = HashGridConfig::instant_ngp(aabb_scale);
        let dir_encoding = ShConfig::default();
        Self {
            density: MlpConfig::new(encoding.output_width(), DENSITY_OUTPUT_WIDTH, 64, 1, OutputActivation::None),
            color: MlpConfig::new(
                dir_encoding.output_width() + DENSITY_OUTPUT_WIDTH,
                3,
                64,
                2,
                OutputActivation::Sigmoid,
            ),
            encoding,
            dir_encoding,
        }
    }

    /// Parse instant-ngp's layout (see the module docs; a `loss` and an
    /// `optimizer` may sit beside the components, as in a `--config` file,
    /// and are ignored here: [`ModelConfig`] reads them).
    pub fn from_json(text: &str) -> std::result::Result<Self, ConfigError> {
        config::from_json::<ModelConfig>(text).map(|m| m.network)
    }

    /// [`NetworkConfig::from_json`] of a parsed value.
    pub fn from_value(value: &Value) -> std::result::Result<Self, ConfigError> {
        config::from_value::<ModelConfig>(value).map(|m| m.network)
    }

    /// The components from their JSON forms: the MLPs' widths follow from
    /// the composition where the JSON leaves them out.
    fn compose(json: ModelJson) -> std::result::Result<Self, ConfigError> {
        let with_dims = |mut m: Value, key: &str, input: u32, output: u32| -> std::result::Result<MlpConfig, ConfigError> {
            if let Some(map) = m.as_object_mut() {
                map.entry("n_input_dims").or_insert(json!(input));
                map.entry("n_output_dims").or_insert(json!(output));
            }
            MlpConfig::from_value(&m).map_err(|e| e.within(key))
        };
        let encoding = json.encoding;
        let dir_encoding = json.dir_encoding;
        let density = with_dims(json.network, "network", encoding.output_width(), DENSITY_OUTPUT_WIDTH)?;
        let color = with_dims(json.rgb_network, "rgb_network", dir_encoding.output_width() + DENSITY_OUTPUT_WIDTH, 3)?;
        let c = Self { encoding, dir_encoding, density, color };
        c.validate()?;
        Ok(c)
    }

    /// The JSON layout [`NetworkConfig::from_json`] reads.
    pub fn to_value(&self) -> Value {
        json!({
            "encoding": serde_json::to_value(&self.encoding).unwrap_or(Value::Null),
            "network": self.density.to_value(),
            "dir_encoding": self.dir_encoding.to_value(),
            "rgb_network": self.color.to_value(),
        })
    }

    /// The components must fit together.
    pub fn validate(&self) -> std::result::Result<(), ConfigError> {
        let shape = |field: &str, reason: String| Err(ConfigError::invalid(field, reason));
        if self.density.n_input_dims != self.encoding.output_width() {
            return shape(
                "network.n_input_dims",
                format!("{}, but the encoding gives {}", self.density.n_input_dims, self.encoding.output_width()),
            );
        }
        if self.density.n_output_dims != DENSITY_OUTPUT_WIDTH {
            return shape("network.n_output_dims", format!("{}; the glue expects {DENSITY_OUTPUT_WIDTH}", self.density.n_output_dims));
        }
        let color_in = self.dir_encoding.output_width() + DENSITY_OUTPUT_WIDTH;
        if self.color.n_input_dims != color_in {
            return shape("rgb_network.n_input_dims", format!("{}, but SH + density give {color_in}", self.color.n_input_dims));
        }
        if self.color.n_output_dims != 3 {
            return shape("rgb_network.n_output_dims", format!("{}; a color has 3", self.color.n_output_dims));
        }
        Ok(())
    }
}

/// A `--config` file: instant-ngp's layout, the network's four components
/// plus, optionally, the `loss` and the `optimizer` (tiny-cuda-nn's
/// `{"otype": "Huber"}`, `{"otype": "Adam", ...}`). Any other key is an
/// error naming it.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(try_from = "ModelJson")]
pub struct ModelConfig {
    pub network: NetworkConfig,
    pub loss: Option<LossConfig>,
    pub optimizer: Option<AdamConfig>,
}

impl ModelConfig {
    pub fn from_json(text: &str) -> std::result::Result<Self, ConfigError> {
        config::from_json(text)
    }
}

/// The JSON form of [`ModelConfig`]. Its fields are read in this order, so
/// a file missing several names the first of these.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ModelJson {
    encoding: HashGridConfig,
    dir_encoding: ShConfig,
    /// The MLPs stay JSON until their widths are known.
    network: Value,
    rgb_network: Value,
    #[serde(default)]
    loss: Option<LossConfig>,
    #[serde(default)]
    optimizer: Option<AdamConfig>,
}

impl TryFrom<ModelJson> for ModelConfig {
    type Error = String;
    fn try_from(mut json: ModelJson) -> std::result::Result<Self, String> {
        let (loss, optimizer) = (json.loss.take(), json.optimizer.take());
        let network = NetworkConfig::compose(json).map_err(|e| e.to_serde::<serde_json::Error>().to_string())?;
        Ok(Self { network, loss, optimizer })
    }
}

/// The network on one device, with scratch for batches up to `max_batch`.
pub struct NerfNetwork {
    config: NetworkConfig,
    max_batch: u32,
    hash: HashGrid,
    sh: SphericalHarmonics,
    density: Mlp,
    color: Mlp,
    glue_forward: TypedKernel<GlueForward<'static>>,
    glue_backward: TypedKernel<GlueBackward<'static>>,
    encoded: TypedBuffer<f32>,
    /// The occlusion pass's encodings ([`NerfNetwork::record_occlusion_density`]),
    /// which a [`NetworkBatch::reuse`] forward copies from.
    occlusion_encoded: TypedBuffer<f32>,
    density_out: TypedBuffer<f32>,
    sh_out: TypedBuffer<f32>,
    color_in: TypedBuffer<f32>,
    d_color_in: TypedBuffer<f32>,
    d_density_out: TypedBuffer<f32>,
    d_encoded: TypedBuffer<f32>,
}

impl NerfNetwork {
    /// Build every component, initialise the parameters from `seed`, and
    /// zero the gradients.
    pub fn new(device: &dyn Device, config: NetworkConfig, max_batch: u32, seed: u64) -> Result<Self> {
        config.validate().map_err(ModelError::config(Component::Network))?;
        let hash = HashGrid::new(device, config.encoding.clone())?;
        hash.init(device, seed)?;
        let sh = SphericalHarmonics::new(device, config.dir_encoding)?;
        let density = Mlp::new(device, &config.density, max_batch)?;
        density.init(device, seed.wrapping_add(1))?;
        let color = Mlp::new(device, &config.color, max_batch)?;
        color.init(device, seed.wrapping_add(2))?;
        let spec: Specialization = [
            ("DENSITY_WIDTH".to_string(), f64::from(DENSITY_OUTPUT_WIDTH)),
            ("SH_WIDTH".to_string(), f64::from(sh.output_width())),
        ]
        .into();
        let rows = max_batch.max(1) as usize;
        let color_width = config.color.n_input_dims as usize;
        let net = Self {
            glue_forward: GlueForward::kernel(device, &spec)?,
            glue_backward: GlueBackward::kernel(device, &spec)?,
            encoded: TypedBuffer::new(device, rows * hash.output_width() as usize)?,
            occlusion_encoded: TypedBuffer::new(device, rows * hash.output_width() as usize)?,
            density_out: TypedBuffer::new(device, rows * DENSITY_OUTPUT_WIDTH as usize)?,
            sh_out: TypedBuffer::new(device, rows * sh.output_width() as usize)?,
            color_in: TypedBuffer::new(device, rows * color_width)?,
            d_color_in: TypedBuffer::new(device, rows * color_width)?,
            d_density_out: TypedBuffer::new(device, rows * DENSITY_OUTPUT_WIDTH as usize)?,
            d_encoded: TypedBuffer::new(device, rows * hash.output_width() as usize)?,
            config,
            max_batch,
            hash,
            sh,
            density,
            color,
        };
        let mut rec = Recording::new();
        net.record_zero_grads(&mut rec);
        rec.submit(device, Default::default())?;
        Ok(net)
    }

    pub fn config(&self) -> &NetworkConfig {
        &self.config
    }
    pub fn max_batch(&self) -> u32 {
        self.max_batch
    }
    pub fn hash_grid(&self) -> &HashGrid {
        &self.hash
    }
    pub fn density_mlp(&self) -> &Mlp {
        &self.density
    }
    pub fn color_mlp(&self) -> &Mlp {
        &self.color
    }

    /// Parameters of all components.
    pub fn n_params(&self) -> usize {
        self.hash.n_params() + self.density.n_params() + self.color.n_params()
    }

    /// The optimizer's groups: the hash table sparse and without weight
    /// decay, the MLP weights dense with it (instant-ngp); each with its f16
    /// copy where the component stores one, which the step keeps in step.
    pub fn param_groups(&self) -> Vec<ParamGroup> {
        vec![
            ParamGroup::hash_table("hash grid", self.hash.params().clone(), self.hash.grads().clone(), self.hash.n_params() as u32)
                .with_half_copy(self.hash.half_table().cloned()),
            ParamGroup::mlp(
                "density MLP",
                self.density.params_buffer().clone(),
                self.density.grads_buffer().clone(),
                self.density.n_params() as u32,
            )
            .with_half_copy(self.density.half_params().cloned()),
            ParamGroup::mlp(
                "color MLP",
                self.color.params_buffer().clone(),
                self.color.grads_buffer().clone(),
                self.color.n_params() as u32,
            )
            .with_half_copy(self.color.half_params().cloned()),
        ]
    }

    pub fn record_zero_grads<'a>(&'a self, rec: &mut Recording<'a>) {
        self.hash.record_zero_grads(rec);
        self.density.record_zero_grads(rec);
        self.color.record_zero_grads(rec);
    }

    fn check(&self, n: u32) -> Result<()> {
        if n > self.max_batch {
            return Err(ModelError::BatchTooLarge { component: Component::Network, n, max: self.max_batch });
        }
        Ok(())
    }

    /// Density MLP -> glue (sigma and the color MLP's input from
    /// `sh_out`): the part the density-only pass shares, after the hash
    /// grid. The encodings are already in `encoded` (`self.encoded` for the
    /// training forward's backward, or the occlusion pass's own buffer).
    fn record_density_part<'a>(
        &'a self,
        rec: &mut Recording<'a>,
        device: &dyn Device,
        encoded: &'a Buffer,
        n: u32,
        sigma: &'a Buffer,
        training: bool,
    ) -> Result<()> {
        if training {
            self.density.record_forward(rec, device, encoded, n, self.density_out.buffer())?;
        } else {
            self.density.record_inference(rec, device, encoded, n, self.density_out.buffer())?;
        }
        let glue = GlueForward {
            fw_density_out: &self.density_out,
            fw_sh: &self.sh_out,
            fw_sigma: ArrayView::assume(sigma),
            fw_color_in: &self.color_in,
        };
        self.glue_forward.dispatch_items(rec, device, &glue, &GlueParams { n }, u64::from(n));
        Ok(())
    }

    fn record_pass<'a>(
        &'a self,
        rec: &mut Recording<'a>,
        device: &dyn Device,
        batch: NetworkBatch<'a>,
        training: bool,
    ) -> Result<()> {
        self.check(batch.n)?;
        let n = batch.n;
        if n == 0 {
            return Ok(());
        }
        // SH first: the glue copies it into the color MLP's input.
        self.sh.record(rec, device, batch.directions, self.sh_out.buffer(), n)?;
        let encoded = self.encoded.buffer();
        match batch.reuse {
            Some(sources) => {
                let reuse = EncodingReuse { sources, previous: self.occlusion_encoded.buffer() };
                self.hash.record_forward_reusing(rec, device, batch.positions, n, reuse, encoded)?
            }
            None => self.hash.record_forward(rec, device, batch.positions, n, encoded)?,
        }
        self.record_density_part(rec, device, encoded, n, batch.sigma, training)?;
        if training {
            self.color.record_forward(rec, device, self.color_in.buffer(), n, batch.rgb)?;
        } else {
            self.color.record_inference(rec, device, self.color_in.buffer(), n, batch.rgb)?;
        }
        Ok(())
    }

    /// Inference: sigma (n) and rgb (n x 3) for `n` points (<= max_batch).
    pub fn record_inference<'a>(&'a self, rec: &mut Recording<'a>, device: &dyn Device, batch: NetworkBatch<'a>) -> Result<()> {
        self.record_pass(rec, device, batch, false)
    }

    /// Density only, for the occupancy grid and the occlusion pass: hash
    /// grid -> density MLP -> sigma, without the SH encoding and the color
    /// MLP (the glue's color input, from stale SH, is not read).
    pub fn record_density<'a>(
        &'a self,
        rec: &mut Recording<'a>,
        device: &dyn Device,
        positions: &'a Buffer,
        n: u32,
        sigma: &'a Buffer,
    ) -> Result<()> {
        self.record_density_into(rec, device, positions, n, sigma, self.encoded.buffer())
    }

    /// [`Self::record_density`] for the occlusion pass's first march: the
    /// encodings are kept apart, for the second march's forward to copy
    /// the rows it shares ([`NetworkBatch::reuse`]) until the next call.
    pub fn record_occlusion_density<'a>(
        &'a self,
        rec: &mut Recording<'a>,
        device: &dyn Device,
        positions: &'a Buffer,
        n: u32,
        sigma: &'a Buffer,
    ) -> Result<()> {
        self.record_density_into(rec, device, positions, n, sigma, self.occlusion_encoded.buffer())
    }

    fn record_density_into<'a>(
        &'a self,
        rec: &mut Recording<'a>,
        device: &dyn Device,
        positions: &'a Buffer,
        n: u32,
        sigma: &'a Buffer,
        encoded: &'a Buffer,
    ) -> Result<()> {
        self.check(n)?;
        if n == 0 {
            return Ok(());
        }
        self.hash.record_forward(rec, device, positions, n, encoded)?;
        self.record_density_part(rec, device, encoded, n, sigma, false)
    }

    /// Training forward: as inference, keeping what the backward needs.
    pub fn record_forward<'a>(&'a self, rec: &mut Recording<'a>, device: &dyn Device, batch: NetworkBatch<'a>) -> Result<()> {
        self.record_pass(rec, device, batch, true)
    }

    /// Backward of the last training forward over the same `positions` and
    /// `n`: from dL/dsigma (n) and dL/drgb (n x 3), *adds* every parameter's
    /// gradient into the components' gradient buffers.
    pub fn record_backward<'a>(
        &'a self,
        rec: &mut Recording<'a>,
        device: &dyn Device,
        positions: &'a Buffer,
        n: u32,
        d_sigma: &'a Buffer,
        d_rgb: &'a Buffer,
    ) -> Result<()> {
        self.check(n)?;
        if n == 0 {
            return Ok(());
        }
        self.color.record_backward(rec, device, self.color_in.buffer(), n, d_rgb, Some(self.d_color_in.buffer()))?;
        let glue = GlueBackward {
            bw_density_out: &self.density_out,
            bw_d_sigma: ArrayView::assume(d_sigma),
            bw_d_color_in: &self.d_color_in,
            bw_d_density_out: &self.d_density_out,
        };
        self.glue_backward.dispatch_items(rec, device, &glue, &GlueParams { n }, u64::from(n));
        self.density.record_backward(
            rec,
            device,
            self.encoded.buffer(),
            n,
            self.d_density_out.buffer(),
            Some(self.d_encoded.buffer()),
        )?;
        self.hash.record_backward(rec, device, positions, n, self.d_encoded.buffer())?;
        Ok(())
    }
}

/// The buffers of one batch through the network.
#[derive(Clone, Copy)]
pub struct NetworkBatch<'a> {
    /// f32 x 3 per point, in the unit cube.
    pub positions: &'a Buffer,
    /// f32 x 3 per point, unit vectors.
    pub directions: &'a Buffer,
    pub n: u32,
    /// Output: f32 per point.
    pub sigma: &'a Buffer,
    /// Output: f32 x 3 per point.
    pub rgb: &'a Buffer,
    /// u32 per point: its row among the last
    /// [`NerfNetwork::record_occlusion_density`]'s points (the same
    /// position, so the same encoding), or `hash_grid::NO_SOURCE`. `None`:
    /// every point is encoded.
    pub reuse: Option<&'a Buffer>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn instant_ngp_json_parses_and_shapes_are_checked() {
        let text = r#"{
            "encoding": {"otype": "HashGrid", "n_levels": 16, "n_features_per_level": 2,
                         "log2_hashmap_size": 19, "base_resolution": 16},
            "network": {"otype": "FullyFusedMLP", "n_neurons": 64, "n_hidden_layers": 1,
                        "activation": "ReLU", "output_activation": "None"},
            "dir_encoding": {"otype": "SphericalHarmonics", "degree": 4},
            "rgb_network": {"otype": "FullyFusedMLP", "n_neurons": 64, "n_hidden_layers": 2,
                            "activation": "ReLU", "output_activation": "Sigmoid"}
        }"#;
        let c = NetworkConfig::from_json(text).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(c.density.n_input_dims, 32);
        assert_eq!(c.color.n_input_dims, 32);
        let missing = NetworkConfig::from_json(r#"{"encoding": {}}"#).unwrap_err().to_string();
        assert!(missing.contains("dir_encoding"), "{missing}");
        let wrong = text.replace(r#""n_neurons": 64, "n_hidden_layers": 2"#, r#""n_neurons": 64, "n_hidden_layers": 2, "n_input_dims": 7"#);
        let e = NetworkConfig::from_json(&wrong).unwrap_err().to_string();
        assert!(e.contains("rgb_network.n_input_dims"), "{e}");
    }

    #[test]
    fn config_json_round_trips() {
        let mut c = NetworkConfig::instant_ngp(2.0);
        c.encoding.log2_hashmap_size = 15;
        let back = NetworkConfig::from_json(&c.to_value().to_string()).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(back, c);
    }
}
