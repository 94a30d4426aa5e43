//! The offline experiment behind `ucavlink sim` (and the scoring `replay` reuses): one flight of
//! the simulated UCAV, the paper's delayed-measurement stream, every predictor on the same data,
//! error statistics, and the files a person reads afterwards (trace.csv, summary.json, PNGs).
pub mod output;
pub mod plot;
pub mod run;
pub mod score;
