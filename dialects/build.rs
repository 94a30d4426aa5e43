//! Generates the `ucav` dialect module from `message_definitions/ucav.xml` (which includes
//! `common.xml`, `standard.xml`, `minimal.xml`).
use std::path::PathBuf;

fn main() {
    let manifest = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").expect("cargo sets it"));
    let defs = manifest.join("message_definitions");
    let out = PathBuf::from(std::env::var("OUT_DIR").expect("cargo sets it"));
    for f in ["ucav.xml", "common.xml", "standard.xml", "minimal.xml"] {
        println!("cargo:rerun-if-changed={}", defs.join(f).display());
    }
    let result = mavlink_bindgen::generate(
        mavlink_bindgen::XmlDefinitions::Files(vec![defs.join("ucav.xml")]),
        &out,
    )
    .unwrap_or_else(|e| panic!("mavlink-bindgen failed on ucav.xml: {e}"));
    mavlink_bindgen::emit_cargo_build_messages(&result);
}
