//! The one error type of the library. Every message names the thing that is wrong.

/// Result with the library's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Everything that can go wrong, by kind. The C API maps each variant to a stable status code.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The path that failed.
        path: String,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// The bytes are not a well-formed safetensors file (header, offsets, truncation).
    #[error("malformed file: {0}")]
    Malformed(String),
    /// A required tensor is absent, or has the wrong dtype, shape or contents.
    #[error("tensor `{tensor}`: {problem}")]
    Tensor {
        /// The tensor's name in the file.
        tensor: String,
        /// What is wrong with it.
        problem: String,
    },
    /// A required metadata entry is absent or invalid.
    #[error("metadata `{key}`: {problem}")]
    Metadata {
        /// The metadata key.
        key: String,
        /// What is wrong with it.
        problem: String,
    },
    /// An input buffer or array has the wrong length.
    #[error("{what}: expected {expected} values, got {got}")]
    Length {
        /// The argument.
        what: String,
        /// The length needed.
        expected: usize,
        /// The length given.
        got: usize,
    },
    /// An output buffer is too small.
    #[error("{what}: buffer holds {got} values, {needed} needed")]
    BufferTooSmall {
        /// The output.
        what: String,
        /// The length needed.
        needed: usize,
        /// The length given.
        got: usize,
    },
    /// An input contains NaN or infinity.
    #[error("{what}: value {index} is not finite ({value})")]
    NonFinite {
        /// The argument.
        what: String,
        /// Index of the first bad value.
        index: usize,
        /// The bad value.
        value: f32,
    },
    /// An argument is invalid for another reason.
    #[error("invalid argument: {0}")]
    InvalidArgument(String),
    /// Two things that must fit together do not (a dynamics file for another body, a state blob of another model).
    #[error("mismatch: {0}")]
    Mismatch(String),
    /// The request is valid but not supported here (an unknown layer type, a SIMD level the CPU lacks).
    #[error("unsupported: {0}")]
    Unsupported(String),
}

impl Error {
    /// Shorthand for [`Error::Tensor`].
    pub fn tensor(tensor: impl Into<String>, problem: impl Into<String>) -> Self {
        Error::Tensor { tensor: tensor.into(), problem: problem.into() }
    }
    /// Shorthand for [`Error::Metadata`].
    pub fn metadata(key: impl Into<String>, problem: impl Into<String>) -> Self {
        Error::Metadata { key: key.into(), problem: problem.into() }
    }
}

/// Checks a slice's length and that every value is finite; `what` names it in the error.
pub fn check_input(what: &str, values: &[f32], expected: usize) -> Result<()> {
    if values.len() != expected {
        return Err(Error::Length { what: what.into(), expected, got: values.len() });
    }
    check_finite(what, values)
}

/// Checks that every value is finite; `what` names the argument in the error.
pub fn check_finite(what: &str, values: &[f32]) -> Result<()> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(Error::NonFinite { what: what.into(), index, value: values[index] }),
        None => Ok(()),
    }
}

/// Checks that every value of tensor `name` is finite (the tensor-named form of
/// [`check_finite`], for file contents and weights).
pub fn check_finite_tensor(name: &str, values: impl Iterator<Item = f32>) -> Result<()> {
    for (i, v) in values.enumerate() {
        if !v.is_finite() {
            return Err(Error::tensor(name, format!("value {i} is not finite ({v})")));
        }
    }
    Ok(())
}
