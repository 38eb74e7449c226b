//! What the model components' calls can get wrong, in one type: every
//! component (hash grid, MLP, optimizer, network) builds its kernels and
//! checks its calls the same way, so its errors differ only in the
//! component they name. Each variant says which component, which config
//! field or buffer, and what was wrong with it. (The losses and the SH
//! encoding check their launches as the device does and report
//! [`yamata_compute::Error::InvalidLaunch`].)

use std::fmt;

use super::config::ConfigError;

/// The component an error is about (its name in messages).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Component {
    HashGrid,
    Mlp,
    Adam,
    Network,
}

impl fmt::Display for Component {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Component::HashGrid => "hash grid",
            Component::Mlp => "MLP",
            Component::Adam => "Adam",
            Component::Network => "network",
        })
    }
}

/// Why a model component could not be built or a call not recorded.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// A bad configuration; the [`ConfigError`] names the field.
    #[error("{component} config: {source}")]
    Config { component: Component, source: ConfigError },
    /// A buffer of a call too small for what the call reads or writes.
    #[error("{component} {buffer}: {holds} need {need} bytes, the buffer has {have}")]
    BufferTooSmall {
        component: Component,
        /// The buffer's name in the call (`input`, `positions`, `dL/doutput`, ...).
        buffer: &'static str,
        /// What it has to hold (`64 rows x 32 floats`).
        holds: String,
        need: u64,
        have: u64,
    },
    /// A call whose element count overflows the kernels' u32 indices.
    #[error("{component}: {what} overflow the kernels' u32 indices")]
    IndexOverflow { component: Component, what: String },
    /// A training batch larger than the scratch the component was built with.
    #[error("{component} batch of {n} rows exceeds the max_batch of {max} it was created with")]
    BatchTooLarge { component: Component, n: u32, max: u32 },
    /// A kernel variant whose per-invocation loop would run past the
    /// driver's loop limit ([`yamata_compute::DeviceInfo::max_loop_iterations`]).
    #[error("{component} {variant}: a batch of {n} needs {need} loop iterations in one invocation; {driver} ends loops after {limit}")]
    LoopLimit { component: Component, variant: &'static str, n: u32, need: u64, limit: u64, driver: String },
    /// Parameters given that do not match the component's count.
    #[error("{component} parameters: {got} values given, it has {want}")]
    ParamCount { component: Component, got: usize, want: usize },
    /// `WeightGradReduction::Slices(0)`, `::Workgroup(0)` or `::Split(0)`.
    #[error("MLP: WeightGradReduction::Slices, ::Workgroup and ::Split need at least one slice or workgroup")]
    NoSlices,
    /// A tile shape asked of a pass that has no kernel in it
    /// ([`crate::model::mlp::TileShape::Wide`] has no split backward).
    #[error("MLP: the {shape} tile shape has no {pass} kernel")]
    NoShapeKernel { shape: &'static str, pass: &'static str },
    /// An optimizer parameter group whose `params` or `grads` buffer is too
    /// small for its `len`.
    #[error("Adam parameter group `{group}`: {len} parameters need {need} bytes; {buffer} has {have}")]
    GroupTooSmall { group: String, buffer: &'static str, len: u32, need: u64, have: u64 },
    /// An optimizer parameter group whose `params` and `grads` are one buffer.
    #[error("Adam parameter group `{group}`: params and grads are the same buffer")]
    GroupAliased { group: String },
    #[error(transparent)]
    Device(#[from] yamata_compute::Error),
}

impl ModelError {
    /// `ConfigError -> ModelError` for `component` (for `map_err`).
    pub fn config(component: Component) -> impl FnOnce(ConfigError) -> ModelError {
        move |source| ModelError::Config { component, source }
    }
}

pub type Result<T> = std::result::Result<T, ModelError>;

/// `buffer` of `component` must hold `floats` f32s (`holds` says what they are).
pub(crate) fn check_floats(
    component: Component,
    buffer: &'static str,
    size: u64,
    floats: u64,
    holds: impl FnOnce() -> String,
) -> Result<()> {
    let need = 4 * floats;
    if size < need {
        return Err(ModelError::BufferTooSmall { component, buffer, holds: holds(), need, have: size });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_name_the_component_and_the_buffer() {
        let e = check_floats(Component::Mlp, "dL/doutput", 12, 8, || "2 rows x 4 floats".into()).unwrap_err();
        assert_eq!(e.to_string(), "MLP dL/doutput: 2 rows x 4 floats need 32 bytes, the buffer has 12");
        assert!(check_floats(Component::HashGrid, "positions", 32, 8, String::new).is_ok());
        let e = ModelError::config(Component::HashGrid)(ConfigError::invalid("n_levels", "0; takes 1..=32"));
        assert!(e.to_string().starts_with("hash grid config: ") && e.to_string().contains("n_levels"), "{e}");
    }
}
