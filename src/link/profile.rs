//! Link profiles: a TOML file (or a built-in from `configs/links/`) giving each direction's
//! delay, impairments, ordering and queue bound. Unknown and missing keys are errors naming the
//! key and the file.

use std::path::Path;

use serde::Deserialize;

use super::LinkError;
use super::delay::{DelayProcess, SumDelay};
use super::direction::DirectionConfig;

/// Built-in profiles, by name: the files in `configs/links/`, embedded.
const BUILTINS: [(&str, &str); 4] = [
    ("paper", include_str!("../../configs/links/paper.toml")),
    ("zero", include_str!("../../configs/links/zero.toml")),
    ("wsn", include_str!("../../configs/links/wsn.toml")),
    ("lossy", include_str!("../../configs/links/lossy.toml")),
];

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ProfileFile {
    link: LinkSection,
    uplink: DirectionConfig,
    downlink: DirectionConfig,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct LinkSection {
    name: String,
    #[serde(default)]
    description: String,
}

/// A whole link: uplink (GCS → vehicle) and downlink (vehicle → GCS).
#[derive(Debug, Clone, PartialEq)]
pub struct LinkProfile {
    /// The profile's name (its `[link]` table's `name`).
    pub name: String,
    /// What the link models, in a line (its `[link]` table's `description`).
    pub description: String,
    /// Where it came from (`built-in link "paper"` or the file's path), for messages.
    pub origin: String,
    /// Ground station to vehicle.
    pub uplink: DirectionConfig,
    /// Vehicle to ground station.
    pub downlink: DirectionConfig,
    max_round_trip_s: f64,
}

impl LinkProfile {
    /// Names accepted by [`LinkProfile::load`] besides paths.
    pub fn builtin_names() -> impl Iterator<Item = &'static str> {
        BUILTINS.iter().map(|&(name, _)| name)
    }

    /// A built-in name (`paper`, `zero`, `wsn`, `lossy`) or a path to a TOML profile.
    pub fn load(name_or_path: &str) -> Result<Self, LinkError> {
        if let Some(&(name, text)) = BUILTINS.iter().find(|&&(name, _)| name == name_or_path) {
            return Self::from_toml_str(text, &format!("built-in link \"{name}\""), None);
        }
        let path = Path::new(name_or_path);
        if !path.exists() {
            return Err(LinkError::Unknown {
                name: name_or_path.to_string(),
                builtins: Self::builtin_names().collect::<Vec<_>>().join(", "),
            });
        }
        let text = std::fs::read_to_string(path).map_err(|source| LinkError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_toml_str(&text, &path.display().to_string(), path.parent())
    }

    /// Parses a profile; `origin` names it in errors, `base_dir` anchors relative trace paths.
    pub fn from_toml_str(
        text: &str,
        origin: &str,
        base_dir: Option<&Path>,
    ) -> Result<Self, LinkError> {
        let file: ProfileFile = toml::from_str(text).map_err(|error| LinkError::Parse {
            origin: origin.to_string(),
            message: error.to_string().trim_end().to_string(),
        })?;
        let mut uplink = file.uplink;
        let mut downlink = file.downlink;
        if let Some(dir) = base_dir {
            uplink.delay.resolve_paths(dir);
            downlink.delay.resolve_paths(dir);
        }
        let mut profile = Self::new(file.link.name, uplink, downlink, origin)?;
        profile.description = file.link.description;
        Ok(profile)
    }

    /// A profile from parts, validated (`origin` names it in errors).
    pub fn new(
        name: String,
        uplink: DirectionConfig,
        downlink: DirectionConfig,
        origin: &str,
    ) -> Result<Self, LinkError> {
        uplink.validate(origin, "uplink")?;
        downlink.validate(origin, "downlink")?;
        let mut profile = Self {
            name,
            description: String::new(),
            origin: origin.to_string(),
            uplink,
            downlink,
            max_round_trip_s: 0.0,
        };
        profile.max_round_trip_s = profile.round_trip_delay(0)?.max_delay_s();
        Ok(profile)
    }

    /// τ_d = τ_up + τ_down (paper Eq. 3) as one process, for the offline delayed stream; seeds
    /// shifted by `seed_offset` exactly as [`super::Direction::new`] shifts them, so the
    /// offline run and the gateway see the same delays.
    pub fn round_trip_delay(&self, seed_offset: u64) -> Result<Box<dyn DelayProcess>, LinkError> {
        Ok(Box::new(SumDelay::new(vec![
            self.uplink.delay.build(seed_offset)?,
            self.downlink.delay.build(seed_offset)?,
        ])))
    }

    /// The bound Δ on τ_d (paper Assumption 1), for the predictor's stability check.
    pub fn max_round_trip_s(&self) -> f64 {
        self.max_round_trip_s
    }
}

#[cfg(test)]
mod tests {
    use std::path::PathBuf;

    use super::*;
    use crate::link::{DelayConfig, ImpairmentConfig};

    /// A scratch file unique to this test process.
    fn write_temp(name: &str, text: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("ucavlink-link-tests-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join(name);
        std::fs::write(&path, text).unwrap();
        path
    }

    const VALID: &str = r#"
[link]
name = "custom"

[uplink]
delay = { kind = "constant", delay_s = 0.1 }

[downlink]
delay = { kind = "hold", max_s = 0.3, hold_s = 0.5, seed = 1 }
impairments = [ { kind = "bernoulli", p = 0.1, seed = 2 } ]
reorder = true
queue_limit = 500
"#;

    #[test]
    fn every_builtin_loads_within_the_paper_bound() {
        for name in LinkProfile::builtin_names() {
            let profile = LinkProfile::load(name).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!(profile.name, name);
            assert!(!profile.description.is_empty());
            let bound_s = profile.max_round_trip_s();
            assert!(bound_s <= 0.6 + 1e-12, "{name}: {bound_s}");
            let mut delay = profile.round_trip_delay(0).unwrap();
            for k in 0..10_000 {
                let d = delay.delay_s(f64::from(k) * 1e-2);
                assert!((0.0..=bound_s).contains(&d), "{name}: {d}");
            }
        }
    }

    #[test]
    fn paper_round_trip_is_the_papers_hold_delay() {
        let profile = LinkProfile::load("paper").unwrap();
        assert_eq!(profile.max_round_trip_s(), 0.6);
        let mut round_trip = profile.round_trip_delay(0).unwrap();
        let mut hold = DelayConfig::Hold {
            max_s: 0.6,
            hold_s: 0.5,
            seed: 12345,
        }
        .build(0)
        .unwrap();
        for k in 0..10_000 {
            let t_s = f64::from(k) * 1e-2;
            assert_eq!(
                round_trip.delay_s(t_s).to_bits(),
                hold.delay_s(t_s).to_bits()
            );
        }
        assert_eq!(round_trip.delay_s(1.0), 0.07172554980546927);
    }

    #[test]
    fn wsn_varies_in_both_directions_with_bursty_loss() {
        let profile = LinkProfile::load("wsn").unwrap();
        for direction in [&profile.uplink, &profile.downlink] {
            let mut delay = direction.delay.build(0).unwrap();
            let first = delay.delay_s(0.0);
            assert!((1..100).any(|k| delay.delay_s(f64::from(k) * 0.1) != first));
            assert!(matches!(
                direction.impairments[0],
                ImpairmentConfig::GilbertElliott { .. }
            ));
        }
    }

    #[test]
    fn a_file_profile_loads_with_its_options() {
        let path = write_temp("valid.toml", VALID);
        let profile = LinkProfile::load(path.to_str().unwrap()).unwrap();
        assert_eq!(profile.name, "custom");
        assert!(profile.downlink.reorder && !profile.uplink.reorder);
        assert_eq!(profile.downlink.queue_limit, 500);
        assert_eq!(profile.uplink.queue_limit, crate::link::DEFAULT_QUEUE_LIMIT);
        assert!((profile.max_round_trip_s() - 0.4).abs() < 1e-12);
        assert_eq!(profile.origin, path.display().to_string());
    }

    /// Loads `text` from a file and returns the error message.
    fn load_error(name: &str, text: &str) -> (String, String) {
        let path = write_temp(name, text);
        let error = LinkProfile::load(path.to_str().unwrap()).unwrap_err();
        (error.to_string(), path.display().to_string())
    }

    #[test]
    fn typos_and_missing_keys_are_named_with_the_file() {
        let cases = [
            (VALID.replace("reorder", "reoder"), "reoder"),
            (VALID.replace("delay_s = 0.1", "delay_ms = 0.1"), "delay_ms"),
            (VALID.replace("max_s = 0.3, ", ""), "max_s"),
            (VALID.replace("\"hold\"", "\"hodl\""), "hodl"),
            (VALID.replace("\"bernoulli\"", "\"bernouli\""), "bernouli"),
            (VALID.replace("p = 0.1, seed = 2", "p = 0.1"), "seed"),
            (
                VALID.replace("name = \"custom\"", "name = \"custom\"\ncolour = 1"),
                "colour",
            ),
            (VALID.replace("[uplink]\n", "[uplinks]\n"), "uplink"),
            (
                VALID.replace("queue_limit = 500", "queue_limit = -5"),
                "queue_limit",
            ),
        ];
        for (index, (text, key)) in cases.iter().enumerate() {
            let (message, path) = load_error(&format!("typo{index}.toml"), text);
            assert!(
                message.contains(key),
                "case {index}: `{key}` not in: {message}"
            );
            assert!(
                message.contains(&path),
                "case {index}: file not in: {message}"
            );
        }
    }

    #[test]
    fn out_of_range_values_are_named_with_their_key_path() {
        let cases = [
            (
                VALID.replace("p = 0.1", "p = 1.5"),
                "downlink.impairments[0].p",
            ),
            (
                VALID.replace("delay_s = 0.1", "delay_s = -0.1"),
                "uplink.delay.delay_s",
            ),
            (
                VALID.replace("hold_s = 0.5", "hold_s = 0.0"),
                "downlink.delay.hold_s",
            ),
            (
                VALID.replace("queue_limit = 500", "queue_limit = 0"),
                "downlink.queue_limit",
            ),
            (
                VALID.replace("delay_s = 0.1", "delay_s = nan"),
                "uplink.delay.delay_s",
            ),
        ];
        for (index, (text, key)) in cases.iter().enumerate() {
            let (message, path) = load_error(&format!("range{index}.toml"), text);
            assert!(
                message.contains(key) && message.contains(&path),
                "case {index}: {message}"
            );
        }
    }

    #[test]
    fn the_example_trace_profile_loads_from_the_repository() {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/configs/links/trace-example.toml"
        );
        let profile = LinkProfile::load(path).unwrap();
        let mut downlink = profile.downlink.delay.build(0).unwrap();
        let expected_s = 0.08 + 0.05 * (1.0 - (std::f64::consts::TAU * 0.7).cos()) + 0.1;
        assert!((downlink.delay_s(7.0) - expected_s).abs() < 1e-4);
        assert_eq!(downlink.delay_s(17.0), downlink.delay_s(7.0));
        assert!((profile.max_round_trip_s() - 0.02 - downlink.max_delay_s()).abs() < 1e-12);
    }

    #[test]
    fn unknown_names_list_the_builtins() {
        let message = LinkProfile::load("no-such-link").unwrap_err().to_string();
        assert!(
            message.contains("no-such-link") && message.contains("paper, zero, wsn, lossy"),
            "{message}"
        );
    }

    #[test]
    fn trace_paths_are_relative_to_the_profile() {
        write_temp("delays.csv", "t_s,delay_s\n0,0.1\n10,0.2\n");
        let text = VALID.replace(
            "delay = { kind = \"constant\", delay_s = 0.1 }",
            "delay = { kind = \"trace\", file = \"delays.csv\", loop = true }",
        );
        let path = write_temp("traced.toml", &text);
        let profile = LinkProfile::load(path.to_str().unwrap()).unwrap();
        let mut uplink = profile.uplink.delay.build(0).unwrap();
        assert!((uplink.delay_s(5.0) - 0.15).abs() < 1e-12);
        assert!((profile.max_round_trip_s() - 0.5).abs() < 1e-12);

        let broken = write_temp("broken.csv", "t_s,delay_s\n0,0.1\n1,x\n");
        let text = VALID.replace(
            "delay = { kind = \"constant\", delay_s = 0.1 }",
            &format!(
                "delay = {{ kind = \"trace\", file = \"{}\" }}",
                broken.display()
            ),
        );
        let (message, _) = load_error("broken.toml", &text);
        assert!(
            message.contains("broken.csv") && message.contains("line 3"),
            "{message}"
        );
    }

    mod properties {
        use proptest::prelude::*;

        use super::*;

        proptest! {
            #![proptest_config(ProptestConfig::with_cases(500))]

            /// Arbitrary text, and the valid profile with one span replaced by arbitrary text,
            /// load or fail with an error; never a panic.
            #[test]
            fn any_text_loads_or_errs(
                noise in "\\PC{0,200}",
                at in 0usize..400,
                cut in 0usize..20,
            ) {
                let _ = LinkProfile::from_toml_str(&noise, "noise.toml", None);
                let mut text = VALID.to_string();
                let start = text.char_indices().map(|(i, _)| i).find(|&i| i >= at.min(text.len() - 1)).unwrap_or(0);
                let end = text.char_indices().map(|(i, _)| i).find(|&i| i >= start + cut).unwrap_or(text.len());
                text.replace_range(start..end, &noise);
                if let Ok(profile) = LinkProfile::from_toml_str(&text, "mutated.toml", None) {
                    prop_assert!(profile.max_round_trip_s().is_finite());
                }
            }
        }
    }
}
