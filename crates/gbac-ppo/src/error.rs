use thiserror::Error;

/// What can stop training; each message says what happened and what to do.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum PpoError {
    /// A setting is out of range or inconsistent.
    #[error("invalid training configuration: {0}")]
    Config(String),
    /// The environments failed.
    #[error("environment: {0}")]
    Env(#[from] gbac_envs::EnvError),
    /// The model refused its input.
    #[error("model: {0}")]
    Network(#[from] gbac_networks::NetworkError),
    /// A loss or gradient became NaN or infinite.
    #[error(
        "update {update}: {what} is not finite ({value}); the run stopped and the last good checkpoint is kept; lower the learning rates or check the observations"
    )]
    NonFinite {
        /// The update that diverged.
        update: u64,
        /// Which quantity.
        what: &'static str,
        /// Its value.
        value: f64,
    },
    /// Reading or writing the run directory failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: std::path::PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// Another process is writing the run directory (it holds its lock, [`crate::RunLock`]).
    #[error(
        "{dir} is in use by {holder}: another trainer, resume or test writes it. Wait for that one to end (or stop it), or choose another run directory (--run-dir)"
    )]
    RunDirInUse {
        /// The run directory.
        dir: std::path::PathBuf,
        /// Who holds it: its process id and command, as its lock file says.
        holder: String,
    },
    /// A checkpoint could not be written (disk full, permissions); the previous one at
    /// `path`, if any, is whole, and the partial temp file was removed.
    #[error(
        "writing checkpoint {path} failed: {source}; the partial file was removed and {path} {kept}"
    )]
    CheckpointWrite {
        /// The checkpoint that was being written.
        path: std::path::PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
        /// What is left at `path`.
        kept: &'static str,
    },
    /// A checkpoint could not be read.
    #[error("checkpoint {path}: {reason}")]
    Checkpoint {
        /// The file.
        path: std::path::PathBuf,
        /// What is wrong with it.
        reason: String,
    },
}

impl PpoError {
    pub(crate) fn io(path: impl Into<std::path::PathBuf>) -> impl FnOnce(std::io::Error) -> Self {
        let path = path.into();
        move |source| Self::Io { path, source }
    }
}
