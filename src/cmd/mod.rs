//! One file per subcommand; each parses its flags (clap) and calls into the library.
pub mod gateway;
pub mod replay;
pub mod sim;
pub mod sweep;
pub mod tlog;
