//! tlog reading and writing (SPEC 6); offline replay and scoring of captured logs come later.

pub mod tlog;
