//! File-system errors that name the path or action they concern: the one I/O error type every module wraps.

/// An I/O error with the path or action it concerns ("writing out/rm/rm.json: ...").
#[derive(Debug, thiserror::Error)]
#[error("{context}: {source}")]
pub struct IoError {
    /// What was being done, naming the file or folder.
    pub context: String,
    /// The operating system's error.
    #[source]
    pub source: std::io::Error,
}

impl IoError {
    /// An I/O error with the path or action it concerns.
    pub fn new(context: impl Into<String>, source: std::io::Error) -> Self {
        IoError {
            context: context.into(),
            source,
        }
    }
}
