//! The `oswm` command line: argument parsing ([`commands`]) and printing ([`output`]) over
//! the library of the paper's loop, `oswm-lab`, and the engine crates.

pub mod commands;
pub mod error;
pub mod output;
