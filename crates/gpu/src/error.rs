//! Errors of the GPU runtime.

use thiserror::Error;

/// Everything that can go wrong between asking for an adapter and reading a result back.
#[derive(Debug, Error)]
pub enum GpuError {
    /// No adapter on any of the backends that were tried.
    #[error("no GPU adapter found (backends tried: {tried}); install a Vulkan driver (e.g. Mesa lavapipe) or use the CPU path")]
    NoAdapter { tried: String },
    /// Only a software adapter was found and the caller refused one (it has a faster CPU path).
    #[error("{adapter} is a software adapter (no GPU): the candle CPU path is faster")]
    SoftwareAdapter { adapter: String },
    /// The adapter lacks a feature the runtime needs.
    #[error("adapter {adapter:?} lacks the feature {feature}")]
    MissingFeature { adapter: String, feature: String },
    /// A limit of the adapter is below what the runtime needs.
    #[error("adapter {adapter:?}: limit {limit} is {available}, the runtime needs {needed}")]
    MissingLimit { adapter: String, limit: &'static str, needed: u64, available: u64 },
    /// `request_device` failed.
    #[error("requesting a device from {adapter:?} failed: {message}")]
    RequestDevice { adapter: String, message: String },
    /// The device was lost (driver reset, removed GPU, out of memory, destroyed).
    #[error("GPU device lost: {0}")]
    DeviceLost(String),
    /// wgpu reported a validation or out-of-memory error.
    #[error("GPU error during {context}: {message}")]
    Device { context: String, message: String },
    /// Mapping a buffer for read-back failed.
    #[error("reading a GPU buffer back failed: {0}")]
    Map(String),
    /// A buffer or tensor has the wrong size for the operation.
    #[error("shape mismatch in {op}: {message}")]
    Shape { op: &'static str, message: String },
    /// A buffer would exceed the device's binding limit.
    #[error("buffer {label:?} of {bytes} bytes exceeds the device's storage binding limit of {limit} bytes")]
    TooLarge { label: String, bytes: u64, limit: u64 },
    /// The checkpoint or a model input is inconsistent with the config.
    #[error("model: {0}")]
    Model(String),
}

/// Result alias of the crate.
pub type Result<T> = std::result::Result<T, GpuError>;
