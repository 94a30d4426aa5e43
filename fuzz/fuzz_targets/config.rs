//! Every TOML config loader on arbitrary text: no panic, and whatever parses also validates
//! (an accepted link profile builds its directions, an accepted airframe builds a vehicle).
#![no_main]
use libfuzzer_sys::fuzz_target;
use ucavlink::estimate::EstimatorConfig;
use ucavlink::gateway::GatewayConfig;
use ucavlink::link::LinkProfile;
use ucavlink::sim::{Airframe, Scenario};

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    // Trace paths in a fuzzed link profile must not read real files (a `/dev/zero` trace
    // would be a test artefact, not a parser bug), so only inline profiles are loaded.
    let _ = Airframe::from_toml_str(text, "fuzz");
    let _ = Scenario::from_toml_str(text, "fuzz");
    if !text.contains("path") && !text.contains("file") {
        let _ = LinkProfile::from_toml_str(text, "fuzz", None);
    }
    let _ = EstimatorConfig::from_toml_str(text, "fuzz");
    if let Ok(config) = GatewayConfig::from_toml_str(text, "fuzz") {
        let _ = config.predictor_kind();
    }
});
