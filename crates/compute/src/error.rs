use crate::BackendKind;

/// Errors of the device API. Every variant is something a user or a driver
/// can cause, so none of them is a panic anywhere in the tree.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The backend's run-time library or driver is not installed.
    #[error("{backend}: {what} not found ({detail}); install it with `apt-get install {package}`")]
    MissingDriver { backend: BackendKind, what: String, package: String, detail: String },

    /// The library loaded but offers no usable device.
    #[error("{backend}: no usable device: {reason}")]
    NoDevice { backend: BackendKind, reason: String },

    #[error("{device}: out of device memory allocating {bytes} bytes")]
    OutOfMemory { device: String, bytes: u64 },

    /// A kernel did not build. Carries the generated source the driver saw
    /// and the driver's log.
    #[error("{device}: kernel `{kernel}` failed to compile for {target}:\n{log}")]
    Compile { device: String, kernel: String, target: String, generated: String, log: String },

    /// The kernel needs something the device lacks (e.g. float atomics).
    #[error("{device}: kernel `{kernel}` needs {feature}, which this device does not have")]
    Unsupported { device: String, kernel: String, feature: String },

    /// A dispatch that does not match the kernel's interface or the device's limits.
    #[error("invalid launch of `{kernel}`: {reason}")]
    InvalidLaunch { kernel: String, reason: String },

    /// A buffer access out of range or of the wrong size.
    #[error("buffer access out of range: {0}")]
    BufferRange(String),

    /// An object from another device or backend was passed in.
    #[error("{0} belongs to another device")]
    ForeignObject(&'static str),

    /// A setting (an environment variable) with a value that means nothing.
    #[error("{0}")]
    InvalidSetting(String),

    /// Anything else the driver reports.
    #[error("{backend} driver error: {message}")]
    Driver { backend: BackendKind, message: String },

    #[error(transparent)]
    Kernelgen(#[from] yamata_kernelgen::Error),
}

pub type Result<T> = std::result::Result<T, Error>;
