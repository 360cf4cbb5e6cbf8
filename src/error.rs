//! The crate-wide error type: one variant per module error, each with structured fields.

/// Every error rmi returns. Each module owns its own error enum; this wraps them.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error(transparent)]
    Sim(#[from] crate::sim::Error),
    #[error(transparent)]
    Render(#[from] crate::render::Error),
    #[error(transparent)]
    Scene(#[from] crate::scene::Error),
    #[error(transparent)]
    Robot(#[from] crate::robot::Error),
    #[error(transparent)]
    Rm(#[from] crate::rm::Error),
    #[error(transparent)]
    Infer(#[from] crate::infer::Error),
    #[error(transparent)]
    Eval(#[from] crate::eval::Error),
    #[error(transparent)]
    Nn(#[from] crate::nn::Error),
    #[error(transparent)]
    Task(#[from] crate::task::Error),
    #[error(transparent)]
    Recording(#[from] crate::recording::Error),
    #[error(transparent)]
    Env(#[from] crate::env::Error),
    #[error(transparent)]
    Demo(#[from] crate::demo::DatasetError),
    #[error("{context}: {source}")]
    Io {
        context: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{0}")]
    Usage(String),
}

/// `Result` with rmi's [`Error`] as the default error type.
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl From<crate::io_error::IoError> for Error {
    fn from(e: crate::io_error::IoError) -> Self {
        Error::Io {
            context: e.context,
            source: e.source,
        }
    }
}

impl Error {
    /// An I/O error with the path or action it concerns.
    pub fn io(context: impl Into<String>, source: std::io::Error) -> Self {
        Error::Io {
            context: context.into(),
            source,
        }
    }
}
