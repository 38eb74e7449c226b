//! What stops a run: training (a step, the settings, divergence), loading
//! its data or checkpoint, and writing its outputs, in one error type. The
//! other errors of the crate are per concept: [`ConfigError`] for configs,
//! [`DatasetError`] for data, [`CheckpointError`] for the saved pair,
//! [`OutputError`] / [`MetricsError`] / [`WriteError`] for outputs, and
//! [`ModelError`] for the model components; a run wraps whichever stopped it.
//!
//! [`ConfigError`]: crate::model::config::ConfigError

use std::path::PathBuf;

use crate::checkpoint::CheckpointError;
use crate::dataset::DatasetError;
use crate::eval::{MetricsError, OutputError};
use crate::io::WriteError;
use crate::model::ModelError;

/// Anything that stops a run. The large causes are boxed, so a `Result`
/// stays small on the training step's hot path.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error(transparent)]
    Device(#[from] yamata_compute::Error),
    #[error(transparent)]
    Model(Box<ModelError>),
    #[error("training settings: {0}")]
    Settings(String),
    #[error("training diverged at step {step}: the loss is {loss}")]
    Diverged { step: u64, loss: f32 },
    #[error("step {step}: tensor `{tensor}` holds a non-finite value at element {index}; nothing was saved (the last good checkpoint is kept)")]
    NonFinite { step: u64, tensor: String, index: usize },
    #[error("training diverged again after {rollbacks} rollbacks, at step {step} ({cause}), with the learning rate already lowered to {learning_rate:e}; the last good checkpoint (step {good_step}) is kept in {}: lower --lr and train again", out.display())]
    GaveUp { rollbacks: u32, step: u64, cause: String, learning_rate: f64, good_step: u64, out: PathBuf },
    #[error("interrupted at step {step}: the run is saved in {}; continue it with `yamata train --data {} --out {} --resume`", out.display(), data.display(), out.display())]
    Interrupted { step: u64, data: PathBuf, out: PathBuf },
    #[error(transparent)]
    Checkpoint(Box<CheckpointError>),
    #[error(transparent)]
    Dataset(Box<DatasetError>),
    #[error(transparent)]
    Output(Box<OutputError>),
    #[error(transparent)]
    Write(Box<WriteError>),
    #[error(transparent)]
    Metrics(#[from] MetricsError),
    #[error("{}: {msg}", path.display())]
    File { path: PathBuf, msg: String },
    #[error("{0}")]
    Invalid(String),
}

boxed_from!(RunError:
    Model(ModelError),
    Checkpoint(CheckpointError),
    Dataset(DatasetError),
    Output(OutputError),
    Write(WriteError),
);

pub type Result<T> = std::result::Result<T, RunError>;
