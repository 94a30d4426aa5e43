//! Offline flights: [`flight`] drives the built-in vehicle and the engine on a virtual clock
//! (what `ucavlink sim` and `sweep` run), [`ground`] scores what the engine sends the ground
//! (for them and for `replay`), [`result`] holds what a flight produced, [`score`] the
//! error statistics, [`output`] and [`plot`] the files a person reads afterwards (trace.csv,
//! summary.json, PNGs). `run` is the estimator's ideal test bench (tests only).
pub mod flight;
pub mod ground;
pub mod output;
pub mod plot;
pub mod result;
#[cfg(test)]
pub mod run;
pub mod score;
