//! tlog files (being built).
