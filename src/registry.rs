//! The stage registry: `type` name to a builder that deserializes the stage's own
//! `deny_unknown_fields` config from its TOML table and builds the runtime stage.
//! A stage in its own crate is added with `Registry::register::<ItsPlugin>()`.

use inclino_sdk::{Access, SiteContext, Stage, StagePlugin};

use crate::site::StageSpec;

type BuildFn = fn(toml::Table, &SiteContext) -> Result<Box<dyn Stage>, String>;

fn build_with<P: StagePlugin>(
    options: toml::Table,
    site: &SiteContext,
) -> Result<Box<dyn Stage>, String> {
    let config: P::Config = options
        .try_into()
        .map_err(|e: toml::de::Error| e.message().trim().to_string())?;
    P::build(config, site).map_err(|e| e.to_string())
}

/// Stage types by name, each with what it reads and writes (`StagePlugin::ACCESS`).
pub struct Registry {
    entries: Vec<(&'static str, BuildFn, Access)>,
}

/// A stage that could not be built; names the site file line and the stage.
#[derive(Debug, thiserror::Error)]
#[error("line {line}: stage {index} (type = \"{type_name}\"): {message}")]
pub struct StageBuildError {
    pub line: usize,
    pub index: usize,
    pub type_name: String,
    pub message: String,
}

impl Registry {
    /// An empty registry.
    pub fn empty() -> Self {
        Self {
            entries: Vec::new(),
        }
    }

    /// The stages that ship with inclino.
    pub fn builtin() -> Self {
        let mut r = Self::empty();
        r.register::<inclino_temperature::TemperatureStage>();
        r.register::<inclino_misalignment::MisalignmentStage>();
        r.register::<inclino_orientation::OrientationStage>();
        r.register::<inclino_deviation::DeviationStage>();
        r.register::<inclino_anomaly::AnomalyStage>();
        r.register::<crate::external::ExternalStage>();
        r.register::<inclino_uncertainty::UncertaintyStage>();
        r.register::<inclino_tilt_rate::TiltRateStage>();
        r.register::<inclino_health::HealthStage>();
        r.register::<inclino_movement::MovementStage>();
        r
    }

    /// Adds (or replaces) a stage type.
    pub fn register<P: StagePlugin>(&mut self) {
        self.entries.retain(|(name, _, _)| *name != P::TYPE);
        self.entries.push((P::TYPE, build_with::<P>, P::ACCESS));
    }

    /// The registered type names.
    pub fn types(&self) -> Vec<&'static str> {
        self.entries.iter().map(|(n, _, _)| *n).collect()
    }

    /// What a registered type reads and writes; `None` for a type not registered.
    pub fn access(&self, type_name: &str) -> Option<Access> {
        self.entries
            .iter()
            .find(|(n, _, _)| *n == type_name)
            .map(|(_, _, a)| *a)
    }

    /// Every registered type with its declaration, in registration order.
    pub fn declarations(&self) -> Vec<(&'static str, Access)> {
        self.entries.iter().map(|(n, _, a)| (*n, *a)).collect()
    }

    /// Builds one configured stage.
    pub fn build(
        &self,
        spec: &StageSpec,
        site: &SiteContext,
    ) -> Result<Box<dyn Stage>, StageBuildError> {
        let error = |message: String| StageBuildError {
            line: spec.line,
            index: spec.index,
            type_name: spec.type_name.clone(),
            message,
        };
        let (_, build, _) = self
            .entries
            .iter()
            .find(|(n, _, _)| *n == spec.type_name)
            .ok_or_else(|| {
                error(format!(
                    "unknown stage type; known types: {}",
                    self.types().join(", ")
                ))
            })?;
        build(spec.options.clone(), site).map_err(error)
    }
}
