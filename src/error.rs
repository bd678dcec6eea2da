//! Errors of the safe API. Each kind maps one-to-one onto a `KdrStatus` of the C ABI.

use std::fmt;

/// What went wrong, coarsely: the C ABI returns this as its status code.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ErrorKind {
    /// A required pointer was NULL (C ABI only).
    NullPointer,
    /// A count, stride, flag or option value is out of its domain.
    InvalidArgument,
    /// Mesh data is malformed: an index out of range, too many triangles, ...
    InvalidGeometry,
    /// The call is not valid in the scene's current state (e.g. tracing an unbuilt scene).
    InvalidState,
    /// An allocation failed; the scene is unchanged.
    OutOfMemory,
    /// A file could not be opened or read.
    Io,
    /// A file was read but is not valid Wavefront OBJ (the message names the line), or holds no
    /// triangle that can be hit.
    Parse,
    /// A bug in kdray (a caught panic).
    Internal,
}

/// An error with a message that names the argument or element at fault.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Error {
    kind: ErrorKind,
    message: String,
}

impl Error {
    pub fn new(kind: ErrorKind, message: impl Into<String>) -> Self {
        Error {
            kind,
            message: message.into(),
        }
    }
    pub fn kind(&self) -> ErrorKind {
        self.kind
    }
    pub fn message(&self) -> &str {
        &self.message
    }
    /// Prefixes the message with the name of the function it came from (`"kdr_scene_build: ..."`).
    pub fn context(mut self, function: &str) -> Self {
        self.message = format!("{function}: {}", self.message);
        self
    }
    pub(crate) fn invalid_argument(message: impl Into<String>) -> Self {
        Self::new(ErrorKind::InvalidArgument, message)
    }
    pub(crate) fn invalid_geometry(message: impl Into<String>) -> Self {
        Self::new(ErrorKind::InvalidGeometry, message)
    }
    pub(crate) fn out_of_memory(what: &str) -> Self {
        Self::new(
            ErrorKind::OutOfMemory,
            format!("out of memory while allocating {what}"),
        )
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.message)
    }
}

impl std::error::Error for Error {}

pub type Result<T> = std::result::Result<T, Error>;

/// `Vec::try_reserve_exact` with our error: every large allocation of a build goes through it so
/// that an impossible scene reports `OutOfMemory` instead of aborting the host process.
pub(crate) fn try_vec<T>(len: usize, what: &str) -> Result<Vec<T>> {
    let mut v = Vec::new();
    v.try_reserve_exact(len)
        .map_err(|_| Error::out_of_memory(what))?;
    Ok(v)
}

/// A copy of `v` in an allocation of its length, out of memory an error ([`try_vec`]).
pub(crate) fn try_copy<T: Copy>(v: &[T], what: &str) -> Result<Vec<T>> {
    let mut copy = try_vec(v.len(), what)?;
    copy.extend_from_slice(v);
    Ok(copy)
}
