//! Scenario files (RON): the whole description of a run. See README.md for an annotated example.
//!
//! Parsing is strict: unknown fields, unknown system names and out-of-range values are errors
//! that name the file, the line and the column and say what was expected.

use crate::registry::{DynPlugin, Registry};
use serde::de::{self, DeserializeSeed, MapAccess, Visitor};
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use std::cell::RefCell;
use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Version of the scenario format this build reads.
pub const SCENARIO_VERSION: u32 = 1;

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Format version (must be 1).
    pub version: u32,
    pub name: String,
    /// Seed of the random insertion.
    #[serde(default)]
    pub seed: u64,
    pub dimension: DimensionSpec,
    pub column: ColumnSpec,
    pub materials: Vec<MaterialSpec>,
    pub species: Vec<SpeciesSpec>,
    pub walls: Vec<WallSpec>,
    pub particles: ParticleSource,
    pub time_step: TimeStep,
    /// Simulated time to run \[s\].
    pub duration: f64,
    #[serde(default)]
    pub stop_when: Vec<StopCondition>,
    /// Softened stiffness: Young's moduli of particles and walls are multiplied by this factor
    /// for the dynamics (1 = real stiffness).
    #[serde(default = "one")]
    pub stiffness_factor: f64,
    /// The systems of a step (sorted stably into the step order).
    pub systems: Vec<SystemEntry>,
    #[serde(default)]
    pub output: OutputSpec,
}

fn one() -> f64 {
    1.0
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum DimensionSpec {
    /// Sphere centres in the plane z = 0; the gas cells have the column's depth.
    Quasi2d,
    /// Full 3D in [0, width] x [0, height] x [0, depth].
    ThreeD,
}

#[derive(Clone, Copy, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ColumnSpec {
    /// x extent \[m\].
    pub width: f64,
    /// y extent \[m\] (gravity along -y).
    pub height: f64,
    /// z extent \[m\] (quasi-2D: gas-cell depth D).
    pub depth: f64,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MaterialSpec {
    pub name: String,
    /// E \[Pa\]
    pub youngs_modulus: f64,
    /// nu [-]
    pub poisson_ratio: f64,
    /// rho [kg/m^3]
    pub density: f64,
    /// mu [-]
    #[serde(default = "default_friction")]
    pub friction: f64,
    /// phi \[V\]
    #[serde(default)]
    pub work_function: f64,
}

fn default_friction() -> f64 {
    0.3
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SpeciesSpec {
    pub name: String,
    pub material: String,
    /// R \[m\]
    pub radius: f64,
    /// Share of the inserted particles (the shares sum to 1).
    #[serde(default = "one")]
    pub share: f64,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Side {
    /// x = 0
    Left,
    /// x = width
    Right,
    /// y = 0
    Bottom,
    /// y = height
    Top,
    /// z = 0 (3D only)
    Front,
    /// z = depth (3D only)
    Back,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WallSpec {
    pub side: Side,
    pub material: String,
    #[serde(default)]
    pub conductive: bool,
}

/// Where the particles come from.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub enum ParticleSource {
    /// Random non-overlapping placement in a box (seeded), species by share, at rest.
    Insert { count: usize, region: Region },
    /// A CSV `id,x,y,z,radius[,species,vx,vy,vz,wx,wy,wz,charge]` in metres (as bench/bed.csv or
    /// a run's final_state.csv). A relative path is relative to the scenario file.
    /// `species` is used for rows without a species column.
    Csv {
        path: PathBuf,
        species: Option<String>,
    },
}

#[derive(Clone, Copy, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Region {
    pub min: (f64, f64, f64),
    pub max: (f64, f64, f64),
}

#[derive(Clone, Copy, Debug, Serialize, Deserialize)]
pub enum TimeStep {
    /// dt \[s\].
    Fixed(f64),
    /// A fraction of the smallest species' Rayleigh step (at the dynamics' stiffness).
    RayleighFraction(f64),
}

#[derive(Clone, Copy, Debug, Serialize, Deserialize)]
pub enum StopCondition {
    /// Stop once the largest particle speed is below `speed` [m/s], not before `after` \[s\].
    MaxSpeedBelow { speed: f64, after: f64 },
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OutputSpec {
    /// Particle (and gas) snapshots every this many seconds of simulated time; none if absent.
    pub snapshot_interval: Option<f64>,
    /// Further snapshots at these simulated times \[s\] (each at the step nearest to it), for
    /// instants off the interval's grid (the paper's t = 0.34 s).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub snapshot_times: Vec<f64>,
    /// Checkpoint every this many minutes of wall time.
    pub checkpoint_minutes: f64,
    /// Also checkpoint every this many steps, if set.
    pub checkpoint_steps: Option<u64>,
}

impl Default for OutputSpec {
    fn default() -> Self {
        OutputSpec {
            snapshot_interval: None,
            snapshot_times: Vec::new(),
            checkpoint_minutes: 10.0,
            checkpoint_steps: None,
        }
    }
}

/// One system of the step: a registered name, its period and its typed parameters.
#[derive(Clone, Debug)]
pub struct SystemEntry {
    pub name: String,
    /// Run on every `every`-th DEM step.
    pub every: u64,
    pub params: Box<dyn DynPlugin>,
}

impl SystemEntry {
    /// The parameters as their concrete type, if they are a `P`.
    pub fn params<P: 'static>(&self) -> Option<&P> {
        self.params.as_any().downcast_ref::<P>()
    }
}

thread_local! {
    static PARSING_REGISTRY: RefCell<Option<Arc<Registry>>> = const { RefCell::new(None) };
}

/// Runs `f` with `registry` as the registry that [`SystemEntry`] deserialisation uses.
fn with_registry<T>(registry: &Arc<Registry>, f: impl FnOnce() -> T) -> T {
    let previous = PARSING_REGISTRY.with(|r| r.replace(Some(registry.clone())));
    let out = f();
    PARSING_REGISTRY.with(|r| *r.borrow_mut() = previous);
    out
}

impl Serialize for SystemEntry {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeStruct;
        let mut st = s.serialize_struct("System", 3)?;
        st.serialize_field("name", &self.name)?;
        st.serialize_field("every", &self.every)?;
        st.serialize_field("params", &*self.params)?;
        st.end()
    }
}

struct ParamsSeed(crate::registry::RegistryEntry);

impl<'de> DeserializeSeed<'de> for ParamsSeed {
    type Value = Box<dyn DynPlugin>;
    fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<Self::Value, D::Error> {
        let mut erased = <dyn erased_serde::Deserializer>::erase(d);
        (self.0.parse)(&mut erased).map_err(de::Error::custom)
    }
}

impl<'de> Deserialize<'de> for SystemEntry {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct EntryVisitor;
        impl<'de> Visitor<'de> for EntryVisitor {
            type Value = SystemEntry;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a system entry (name: \"...\", every: k, params: (...))")
            }
            fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<SystemEntry, A::Error> {
                let registry = PARSING_REGISTRY
                    .with(|r| r.borrow().clone())
                    .ok_or_else(|| {
                        de::Error::custom("system entries need a registry to be parsed")
                    })?;
                let (mut entry, mut every, mut params) = (None, None, None);
                while let Some(key) = map.next_key::<String>()? {
                    match key.as_str() {
                        "name" => {
                            let name: String = map.next_value()?;
                            let found = registry.get(&name).ok_or_else(|| {
                                de::Error::custom(format!(
                                    "unknown system `{name}`; known systems: {}",
                                    registry.names().join(", ")
                                ))
                            })?;
                            entry = Some(found.clone());
                        }
                        "every" => {
                            let k: u64 = map.next_value()?;
                            if k == 0 {
                                return Err(de::Error::custom(
                                    "`every` must be at least 1 (DEM steps)",
                                ));
                            }
                            every = Some(k);
                        }
                        "params" => {
                            let e = entry.clone().ok_or_else(|| {
                                de::Error::custom("`name` must come before `params`")
                            })?;
                            params = Some(map.next_value_seed(ParamsSeed(e))?);
                        }
                        other => {
                            return Err(de::Error::unknown_field(
                                other,
                                &["name", "every", "params"],
                            ));
                        }
                    }
                }
                let entry = entry.ok_or_else(|| de::Error::missing_field("name"))?;
                Ok(SystemEntry {
                    name: entry.name.to_string(),
                    every: every.unwrap_or(1),
                    params: params.unwrap_or_else(entry.default),
                })
            }
        }
        d.deserialize_struct("System", &["name", "every", "params"], EntryVisitor)
    }
}

/// A scenario error located in its file.
#[derive(Debug, thiserror::Error)]
#[error("{file}:{line}:{col}: {message}")]
pub struct ScenarioError {
    pub file: String,
    pub line: usize,
    pub col: usize,
    pub message: String,
}

/// A parsed scenario with the file it came from.
#[derive(Clone, Debug)]
pub struct LoadedScenario {
    pub scenario: Scenario,
    /// Directory that relative paths in the scenario are relative to.
    pub base_dir: PathBuf,
    pub file: String,
    pub text: String,
}

impl Scenario {
    /// Reads and validates a scenario file.
    pub fn load(path: &Path, registry: &Arc<Registry>) -> Result<LoadedScenario, ScenarioError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| ScenarioError {
            file: file.clone(),
            line: 0,
            col: 0,
            message: format!("cannot read: {e}"),
        })?;
        let base_dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
        Self::parse(&text, &file, base_dir, registry)
    }

    /// Parses and validates scenario text; `file` names it in errors.
    pub fn parse(
        text: &str,
        file: &str,
        base_dir: PathBuf,
        registry: &Arc<Registry>,
    ) -> Result<LoadedScenario, ScenarioError> {
        let scenario: Scenario = with_registry(registry, || ron::Options::default().from_str(text))
            .map_err(|e: ron::error::SpannedError| ScenarioError {
                file: file.into(),
                line: e.position.line,
                col: e.position.col,
                message: e.code.to_string(),
            })?;
        let loaded = LoadedScenario {
            scenario,
            base_dir,
            file: file.into(),
            text: text.into(),
        };
        loaded.validate()?;
        Ok(loaded)
    }

    /// Serialises to pretty RON (the resolved scenario of a run directory).
    pub fn to_ron(&self) -> String {
        ron::ser::to_string_pretty(self, ron::ser::PrettyConfig::default().struct_names(true))
            .expect("scenario serialises")
    }

    /// The first system entry called `name`.
    pub fn system(&self, name: &str) -> Option<&SystemEntry> {
        self.systems.iter().find(|s| s.name == name)
    }

    /// Applies an override `key.path=value`: the path walks struct fields, list indices or the
    /// `name` of list elements (e.g. `systems.hertz_mindlin.params.restitution=0.5`,
    /// `species.0.radius=5e-5`, `duration=0.1`, `particles.Csv.path=bed.csv`). The value is JSON
    /// (numbers, strings in quotes, null) or, failing that, a bare string; a value with fields
    /// (a RON struct or enum variant) is set one field at a time.
    pub fn set(&mut self, assignment: &str, registry: &Arc<Registry>) -> Result<(), String> {
        let (path, value_text) = assignment
            .split_once('=')
            .ok_or_else(|| format!("--set `{assignment}`: expected key.path=value"))?;
        let value: serde_json::Value = serde_json::from_str(value_text)
            .unwrap_or_else(|_| serde_json::Value::String(value_text.to_string()));
        let mut tree = serde_json::to_value(&*self).map_err(|e| e.to_string())?;
        let mut node = &mut tree;
        for key in path.split('.') {
            node = match node {
                serde_json::Value::Object(map) => {
                    let known: Vec<String> = map.keys().cloned().collect();
                    map.get_mut(key).ok_or_else(|| {
                        format!(
                            "--set `{path}`: no field `{key}` here (fields: {})",
                            known.join(", ")
                        )
                    })?
                }
                serde_json::Value::Array(list) => {
                    let pos = key
                        .parse::<usize>()
                        .ok()
                        .filter(|&i| i < list.len())
                        .or_else(|| {
                            list.iter()
                                .position(|e| e.get("name").and_then(|n| n.as_str()) == Some(key))
                        });
                    let pos = pos
                        .ok_or_else(|| format!("--set `{path}`: no element `{key}` in the list"))?;
                    &mut list[pos]
                }
                _ => return Err(format!("--set `{path}`: `{key}` goes below a plain value")),
            };
        }
        *node = value;
        let updated: Scenario =
            with_registry(registry, || serde_json::from_value(tree)).map_err(|e| {
                let hint = if value_text.contains('(') {
                    format!(
                        " (a value with fields is set one field at a time, \
                         `{path}.Variant.field=value`, e.g. `particles.Csv.path=bed.csv`)"
                    )
                } else {
                    String::new()
                };
                format!("--set `{assignment}`: {e}{hint}")
            })?;
        *self = updated;
        Ok(())
    }
}

impl LoadedScenario {
    /// Error at the first occurrence of `needle` in the text (line 0 if absent).
    pub fn error_at(&self, needle: &str, message: String) -> ScenarioError {
        let (line, col) = self
            .text
            .lines()
            .enumerate()
            .filter(|(_, l)| !l.trim_start().starts_with("//"))
            .find_map(|(k, l)| l.find(needle).map(|c| (k + 1, c + 1)))
            .unwrap_or((0, 0));
        ScenarioError {
            file: self.file.clone(),
            line,
            col,
            message,
        }
    }

    /// Checks what the grammar alone cannot: ranges, references, system prerequisites.
    pub fn validate(&self) -> Result<(), ScenarioError> {
        let s = &self.scenario;
        let check = |ok: bool, needle: &str, msg: String| {
            if ok {
                Ok(())
            } else {
                Err(self.error_at(needle, msg))
            }
        };
        check(
            s.version == SCENARIO_VERSION,
            "version",
            format!(
                "scenario version {} is not supported (expected {SCENARIO_VERSION})",
                s.version
            ),
        )?;
        let c = &s.column;
        check(
            c.width > 0.0 && c.height > 0.0 && c.depth > 0.0,
            "column",
            "column width, height and depth must be > 0 [m]".into(),
        )?;
        for m in &s.materials {
            let at = format!("\"{}\"", m.name);
            check(
                m.youngs_modulus > 0.0,
                &at,
                format!("material {}: youngs_modulus must be > 0 [Pa]", m.name),
            )?;
            check(
                m.poisson_ratio > -1.0 && m.poisson_ratio < 0.5,
                &at,
                format!("material {}: poisson_ratio must be in (-1, 0.5)", m.name),
            )?;
            check(
                m.density > 0.0,
                &at,
                format!("material {}: density must be > 0 [kg/m^3]", m.name),
            )?;
            check(
                m.friction >= 0.0,
                &at,
                format!("material {}: friction must be >= 0", m.name),
            )?;
        }
        let material_exists = |name: &str| s.materials.iter().any(|m| m.name == name);
        check(
            !s.species.is_empty(),
            "species",
            "at least one species is needed".into(),
        )?;
        for sp in &s.species {
            let at = format!("\"{}\"", sp.name);
            check(
                material_exists(&sp.material),
                &format!("\"{}\"", sp.material),
                format!("species {}: unknown material `{}`", sp.name, sp.material),
            )?;
            check(
                sp.radius > 0.0,
                &at,
                format!("species {}: radius must be > 0 [m]", sp.name),
            )?;
            check(
                sp.share >= 0.0,
                &at,
                format!("species {}: share must be >= 0", sp.name),
            )?;
        }
        let shares: f64 = s.species.iter().map(|sp| sp.share).sum();
        check(
            (shares - 1.0).abs() < 1e-9,
            "share",
            format!("species shares must sum to 1 (they sum to {shares})"),
        )?;
        for (k, w) in s.walls.iter().enumerate() {
            check(
                material_exists(&w.material),
                &format!("\"{}\"", w.material),
                format!("wall {k}: unknown material `{}`", w.material),
            )?;
            check(
                s.dimension == DimensionSpec::ThreeD || !matches!(w.side, Side::Front | Side::Back),
                "Front",
                "Front/Back walls exist only in ThreeD".into(),
            )?;
            check(
                s.walls[..k].iter().all(|o| o.side != w.side),
                &format!("{:?}", w.side),
                format!("wall {:?} is listed twice", w.side),
            )?;
        }
        match &s.particles {
            ParticleSource::Insert { count, region } => {
                check(*count > 0, "count", "particles: count must be > 0".into())?;
                let ok = region.min.0 < region.max.0
                    && region.min.1 < region.max.1
                    && (s.dimension == DimensionSpec::Quasi2d || region.min.2 < region.max.2);
                check(
                    ok,
                    "region",
                    "particles: region min must be below max on every axis".into(),
                )?;
            }
            ParticleSource::Csv { species, .. } => {
                if let Some(sp) = species {
                    check(
                        s.species.iter().any(|x| &x.name == sp),
                        "Csv",
                        format!("particles: unknown species `{sp}`"),
                    )?;
                }
            }
        }
        match s.time_step {
            TimeStep::Fixed(dt) => check(
                dt > 0.0,
                "time_step",
                "time_step: Fixed(dt) needs dt > 0 [s]".into(),
            )?,
            TimeStep::RayleighFraction(f) => check(
                f > 0.0 && f <= 1.0,
                "time_step",
                "time_step: RayleighFraction must be in (0, 1]".into(),
            )?,
        }
        check(
            s.duration > 0.0,
            "duration",
            "duration must be > 0 [s]".into(),
        )?;
        check(
            s.stiffness_factor > 0.0 && s.stiffness_factor <= 1.0,
            "stiffness_factor",
            "stiffness_factor must be in (0, 1]".into(),
        )?;
        for sys in &s.systems {
            for req in sys.params.requires() {
                check(
                    s.systems.iter().any(|o| o.name == *req),
                    &format!("\"{}\"", sys.name),
                    format!(
                        "system `{}` needs system `{req}` in the same scenario",
                        sys.name
                    ),
                )?;
            }
        }
        if let Some(i) = s.output.snapshot_interval {
            check(
                i > 0.0,
                "snapshot_interval",
                "output: snapshot_interval must be > 0 [s]".into(),
            )?;
        }
        for &t in &s.output.snapshot_times {
            check(
                t.is_finite() && t >= 0.0,
                "snapshot_times",
                format!("output: snapshot_times must be finite and >= 0 [s], got {t}"),
            )?;
        }
        check(
            s.output.checkpoint_minutes > 0.0,
            "checkpoint_minutes",
            "output: checkpoint_minutes must be > 0".into(),
        )?;
        Ok(())
    }

    /// Resolves a path of the scenario against its directory.
    pub fn resolve(&self, path: &Path) -> PathBuf {
        if path.is_absolute() {
            path.to_path_buf()
        } else {
            self.base_dir.join(path)
        }
    }
}
