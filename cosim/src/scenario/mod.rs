//! The scenario a co-simulation runs: the physics' scenario ([`emslev_model::Scenario`], every
//! section of MODEL.md) and the sections of its deployment ([`deployment`]), one TOML document
//! parsed once. A [`Scenario`] reads as the physics' (it dereferences to it), so the model's
//! functions take it as they are.

mod blocks;
mod deployment;

pub use blocks::*;
pub use deployment::*;
pub use emslev_model::scenario::*;

use std::ops::{Deref, DerefMut};
use std::path::Path;

/// The sections of a scenario document that are the deployment's, not the physics'.
const DEPLOYMENT: &[&str] = &["processes", "placement", "blocks"];

/// A whole scenario document: the physics and where it runs. `Scenario::default()` is the
/// thesis case of chapter 6 on one host, every block in its own process.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Scenario {
    /// Every section the physics reads (`[model]` … `[irregularity]`).
    pub physics: emslev_model::Scenario,
    /// `[processes]`
    pub processes: ProcessesSection,
    /// `[placement]`
    pub placement: PlacementSection,
    /// `[blocks."NAME"]`: FMU block instances (docs/FMI.md).
    pub blocks: std::collections::BTreeMap<String, FmuBlockSection>,
}

impl Deref for Scenario {
    type Target = emslev_model::Scenario;
    fn deref(&self) -> &Self::Target {
        &self.physics
    }
}

impl DerefMut for Scenario {
    fn deref_mut(&mut self) -> &mut Self::Target {
        &mut self.physics
    }
}

impl From<emslev_model::Scenario> for Scenario {
    /// The physics run on one host, every block in its own process.
    fn from(physics: emslev_model::Scenario) -> Self {
        Self {
            physics,
            ..Self::default()
        }
    }
}

/// The document as it is written: the physics' sections, then the deployment's.
#[derive(serde::Serialize)]
struct Written<'a> {
    #[serde(flatten)]
    physics: &'a emslev_model::Scenario,
    processes: &'a ProcessesSection,
    #[serde(skip_serializing_if = "PlacementSection::is_default")]
    placement: &'a PlacementSection,
    #[serde(skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    blocks: &'a std::collections::BTreeMap<String, FmuBlockSection>,
}

impl serde::Serialize for Scenario {
    fn serialize<S: serde::Serializer>(&self, ser: S) -> Result<S::Ok, S::Error> {
        Written {
            physics: &self.physics,
            processes: &self.processes,
            placement: &self.placement,
            blocks: &self.blocks,
        }
        .serialize(ser)
    }
}

impl Scenario {
    /// Reads a scenario file (or the defaults when `path` is `None`) and applies overrides.
    pub fn load(path: Option<&Path>, overrides: &[String]) -> Result<Self, ConfigError> {
        let (text, origin) = read_document(path)?;
        let mut s = Self::from_toml_str(&text, &origin, overrides)?;
        if let Some(dir) = path.and_then(Path::parent) {
            let dir = if dir.as_os_str().is_empty() {
                Path::new(".")
            } else {
                dir
            };
            let dir = std::path::absolute(dir).unwrap_or_else(|_| dir.to_path_buf());
            anchor(&mut s.blocks, &dir);
        }
        Ok(s)
    }

    /// Parses TOML text, merges overrides (of any section), reads the physics and the
    /// deployment and validates both.
    pub fn from_toml_str(
        text: &str,
        origin: &str,
        overrides: &[String],
    ) -> Result<Self, ConfigError> {
        let (physics, mut rest) =
            emslev_model::Scenario::from_toml_str_with(text, origin, overrides, DEPLOYMENT)?;
        let mut part = |name: &str| {
            rest.remove(name)
                .unwrap_or_else(|| toml::Table::new().into())
        };
        let processes: ProcessesSection = from_value(part("processes"), "processes")?;
        let placement: PlacementSection = from_value(part("placement"), "placement")?;
        placement.validate()?;
        let blocks = from_value(part("blocks"), "blocks")?;
        Ok(Self {
            physics,
            processes,
            placement,
            blocks,
        })
    }

    /// The scenario as TOML text (for logs' metadata and the run's resolved scenario).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_else(|e| format!("# cannot serialise scenario: {e}\n"))
    }

    /// Checks every value of the physics and of the deployment.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.physics.validate()?;
        self.placement.validate()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const PLACED: &str = r#"
[processes]
groups = [["controller/*"]]

[placement]
launcher = "desk"
[placement.nodes.track]
host = "rack"
endpoint = "tcp/127.0.0.1:7447"
"#;

    /// The deployment is the co-simulation's: the physics' scenario refuses its sections, the
    /// co-simulation's reads them beside the physics, and writes them back.
    #[test]
    fn deployment_sections_are_read_beside_the_physics() {
        let e = emslev_model::Scenario::from_toml_str(PLACED, "t", &[]).unwrap_err();
        assert!(e.to_string().contains("unknown field `placement`"), "{e}");
        let s = Scenario::from_toml_str(PLACED, "t", &["controller.kp=21000".into()]).unwrap();
        assert_eq!(s.placement.launcher, "desk");
        assert_eq!(s.placement.nodes["track"].host, "rack");
        assert_eq!(s.processes.groups, vec![vec!["controller/*".to_string()]]);
        assert_eq!(s.controller.kp, 21000.0);
        let back = Scenario::from_toml_str(&s.to_toml(), "t", &[]).unwrap();
        assert_eq!(back, s);
        // An override of a deployment key, and its errors named by their key in the file.
        let o = Scenario::from_toml_str(PLACED, "t", &["placement.launcher=bench".into()]).unwrap();
        assert_eq!(o.placement.launcher, "bench");
        let e = Scenario::from_toml_str(PLACED, "t", &["placement.launcer=x".into()]).unwrap_err();
        assert!(e.to_string().starts_with("placement.launcer"), "{e}");
        let e =
            Scenario::from_toml_str(PLACED, "t", &["placement.launcher=a b".into()]).unwrap_err();
        assert!(e.to_string().contains("placement.launcher"), "{e}");
        let e = Scenario::from_toml_str("", "t", &["placment.x=1".into()]).unwrap_err();
        assert!(e.to_string().contains("placement"), "{e}");
    }
}
