//! The one error type of the command line: a message and an exit code.

use std::fmt;

/// Exit code for bad usage or input (missing or invalid file).
pub const EXIT_INPUT: u8 = 2;
/// Exit code for a planning or simulation failure on valid input.
pub const EXIT_FAILURE: u8 = 1;

/// A failure to report: one message that names the file and what is wrong.
#[derive(Debug)]
pub struct CliError {
    code: u8,
    message: String,
}

impl CliError {
    /// Bad input: exit code 2.
    pub fn input(message: impl Into<String>) -> Self {
        Self {
            code: EXIT_INPUT,
            message: message.into(),
        }
    }

    /// Planning or simulation failure: exit code 1.
    pub fn failure(message: impl Into<String>) -> Self {
        Self {
            code: EXIT_FAILURE,
            message: message.into(),
        }
    }

    /// The process exit code.
    pub fn code(&self) -> u8 {
        self.code
    }
}

impl fmt::Display for CliError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.message)
    }
}
