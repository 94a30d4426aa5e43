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
    pub name: String,
    pub description: String,
    /// Where it came from (`built-in link "paper"` or the file's path), for messages.
    pub origin: String,
    pub uplink: DirectionConfig,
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
