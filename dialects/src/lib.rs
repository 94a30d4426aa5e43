//! The ucavlink MAVLink dialect: `ucav.xml` (UCAV_STATE, UCAV_PREDICTION, UCAV_LINK_STATUS,
//! UCAV_ACCEL_COMMAND) on top of `common.xml`, generated at build time by `mavlink-bindgen`.
//! Kept in its own crate so the application rebuilds without regenerating it.
#![allow(
    clippy::all,
    clippy::pedantic,
    missing_docs,
    non_camel_case_types,
    unused
)]

pub use mavlink_core::*;
include!(concat!(env!("OUT_DIR"), "/mod.rs"));
