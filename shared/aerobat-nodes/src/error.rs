//! Errors of the nodes and of the stack config.

use std::path::PathBuf;

/// Why a node refused its construction or one input. Every message names what is wrong.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum NodeError {
    /// A parameter is out of range: the dotted field as written in `config/stack.toml`
    /// (e.g. `bridge.command_timeout_s`) and the reason.
    #[error("`{field}`: {reason}")]
    Config {
        /// Dotted field name.
        field: String,
        /// What is wrong.
        reason: String,
    },
    /// An input message was refused (not finite, out of range, wrong order...); the node
    /// kept its state and the caller counts it as rejected.
    #[error("{0}")]
    Input(String),
}

impl NodeError {
    /// A [`NodeError::Config`].
    pub fn config(field: impl Into<String>, reason: impl Into<String>) -> Self {
        NodeError::Config {
            field: field.into(),
            reason: reason.into(),
        }
    }
}

impl From<aerobat_messages::MessageError> for NodeError {
    fn from(e: aerobat_messages::MessageError) -> Self {
        NodeError::Input(e.to_string())
    }
}

/// Why a stack config file was refused: names the file, and the field or line.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file cannot be read.
    #[error("stack config `{}`: cannot read it: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// Not valid TOML for a stack config (syntax, unknown key, wrong type); the parser's
    /// message gives line, column and key.
    #[error("stack config `{}`: {message}", path.display())]
    Parse {
        /// The file.
        path: PathBuf,
        /// The parser's message.
        message: String,
    },
    /// A value is out of range.
    #[error("stack config `{}`: `{field}`: {reason}", path.display())]
    Invalid {
        /// The file.
        path: PathBuf,
        /// Dotted field.
        field: String,
        /// What is wrong.
        reason: String,
    },
    /// A file the stack config names (vehicle or mission) was refused.
    #[error("stack config `{}`: `{field}`: {message}", path.display())]
    Referenced {
        /// The stack config file.
        path: PathBuf,
        /// The field naming the other file (`stack.vehicle`, `stack.mission`).
        field: &'static str,
        /// The other file's error (it names that file and its field).
        message: String,
    },
}
