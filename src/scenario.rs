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
    /// The systems of a step (sorted stably into the step order): the entries a file lists
    /// without `enabled: false`.
    #[serde(deserialize_with = "enabled_systems")]
    pub systems: Vec<SystemEntry>,
    #[serde(default)]
    pub output: OutputSpec,
    /// Limits of the blow-up check ([`crate::health`]).
    #[serde(default)]
    pub checks: ChecksSpec,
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

/// Limits of the blow-up check that runs during every run ([`crate::health`]) and of the
/// validation of the initial particles.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ChecksSpec {
    /// Largest overlap delta = R_i + R_j - |x_i - x_j| (a wall: R - distance) allowed, as a
    /// fraction of the smaller radius [-]; beyond it the run stops as blown up.
    pub max_overlap: f64,
}

impl Default for ChecksSpec {
    fn default() -> Self {
        ChecksSpec { max_overlap: 0.05 }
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

/// A system entry as a file writes it: `name`, and what it gives of `every`, `params` and
/// `enabled` (an entry of a file that `extends` another changes only what it gives).
#[derive(Clone)]
struct SystemSlot {
    entry: crate::registry::RegistryEntry,
    every: Option<u64>,
    params: Option<Box<dyn DynPlugin>>,
    enabled: Option<bool>,
}

impl SystemSlot {
    /// The entry with the defaults for what the file leaves out (every step, the default
    /// parameters), and whether it is enabled (by default it is).
    fn complete(self) -> (SystemEntry, bool) {
        (
            SystemEntry {
                name: self.entry.name.to_string(),
                every: self.every.unwrap_or(1),
                params: self.params.unwrap_or_else(self.entry.default),
            },
            self.enabled.unwrap_or(true),
        )
    }
}

/// A system entry of a scenario file, enabled or not (`enabled: false`: listed but not run).
#[derive(Clone, Debug)]
struct ListedSystem {
    entry: SystemEntry,
    enabled: bool,
}

impl<'de> Deserialize<'de> for ListedSystem {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let (entry, enabled) = SystemSlot::deserialize(d)?.complete();
        Ok(ListedSystem { entry, enabled })
    }
}

/// `Scenario::systems` as a file lists them: the enabled entries (the disabled ones are kept
/// aside by [`Scenario::parse`] through [`DISABLED`]).
fn enabled_systems<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<SystemEntry>, D::Error> {
    let listed = Vec::<ListedSystem>::deserialize(d)?;
    let mut enabled = Vec::new();
    for l in listed {
        if l.enabled {
            enabled.push(l.entry);
        } else {
            DISABLED.with(|x| x.borrow_mut().push((enabled.len(), l.entry)));
        }
    }
    Ok(enabled)
}

thread_local! {
    static PARSING_REGISTRY: RefCell<Option<Arc<Registry>>> = const { RefCell::new(None) };
    /// The entries with `enabled: false` of the scenario being parsed, each with the number of
    /// enabled entries before it (where `--enable` puts it back).
    static DISABLED: RefCell<Vec<(usize, SystemEntry)>> = const { RefCell::new(Vec::new()) };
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

const SYSTEM_FIELDS: &[&str] = &["name", "every", "params", "enabled"];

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
        Ok(SystemSlot::deserialize(d)?.complete().0)
    }
}

impl<'de> Deserialize<'de> for SystemSlot {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct EntryVisitor;
        impl<'de> Visitor<'de> for EntryVisitor {
            type Value = SystemSlot;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str(
                    "a system entry (name: \"...\", every: k, params: (...), enabled: bool)",
                )
            }
            fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<SystemSlot, A::Error> {
                let registry = PARSING_REGISTRY
                    .with(|r| r.borrow().clone())
                    .ok_or_else(|| {
                        de::Error::custom("system entries need a registry to be parsed")
                    })?;
                let (mut entry, mut every, mut params, mut enabled) = (None, None, None, None);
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
                        "enabled" => enabled = Some(map.next_value()?),
                        other => {
                            return Err(de::Error::unknown_field(other, SYSTEM_FIELDS));
                        }
                    }
                }
                let entry = entry.ok_or_else(|| de::Error::missing_field("name"))?;
                Ok(SystemSlot {
                    entry,
                    every,
                    params,
                    enabled,
                })
            }
        }
        d.deserialize_struct("System", SYSTEM_FIELDS, EntryVisitor)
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
    /// The resolved scenario (`extends` applied, entries with `enabled: false` left out).
    pub scenario: Scenario,
    /// Directory that relative paths in the scenario are relative to.
    pub base_dir: PathBuf,
    pub file: String,
    pub text: String,
    /// The files the scenario extends, nearest first (name and text), where errors that the
    /// file itself does not explain are looked for.
    pub bases: Vec<(String, String)>,
    /// The entries listed with `enabled: false`, each with the number of enabled entries
    /// before it in the list (where [`LoadedScenario::enable`] puts it back).
    pub disabled: Vec<(usize, SystemEntry)>,
}

/// A scenario file that `extends` another (`extends: "base.ron"`, a path relative to this
/// file): every field it gives replaces the base's, except `systems`, whose entries change the
/// base's entry of the same name (the `every`, `params` and `enabled` they give; a name the base
/// does not list is appended).
#[derive(Deserialize)]
#[serde(rename = "Scenario", deny_unknown_fields)]
struct ScenarioPatch {
    extends: PathBuf,
    #[serde(default, deserialize_with = "given")]
    version: Option<u32>,
    #[serde(default, deserialize_with = "given")]
    name: Option<String>,
    #[serde(default, deserialize_with = "given")]
    seed: Option<u64>,
    #[serde(default, deserialize_with = "given")]
    dimension: Option<DimensionSpec>,
    #[serde(default, deserialize_with = "given")]
    column: Option<ColumnSpec>,
    #[serde(default, deserialize_with = "given")]
    materials: Option<Vec<MaterialSpec>>,
    #[serde(default, deserialize_with = "given")]
    species: Option<Vec<SpeciesSpec>>,
    #[serde(default, deserialize_with = "given")]
    walls: Option<Vec<WallSpec>>,
    #[serde(default, deserialize_with = "given")]
    particles: Option<ParticleSource>,
    #[serde(default, deserialize_with = "given")]
    time_step: Option<TimeStep>,
    #[serde(default, deserialize_with = "given")]
    duration: Option<f64>,
    #[serde(default, deserialize_with = "given")]
    stop_when: Option<Vec<StopCondition>>,
    #[serde(default, deserialize_with = "given")]
    stiffness_factor: Option<f64>,
    #[serde(default)]
    systems: Vec<SystemSlot>,
    #[serde(default, deserialize_with = "given")]
    output: Option<OutputSpec>,
    #[serde(default, deserialize_with = "given")]
    checks: Option<ChecksSpec>,
}

/// A file named `*.base.ron` is a base that scenarios extend, not a case of a study.
pub fn is_base(path: &Path) -> bool {
    path.file_name()
        .and_then(|n| n.to_str())
        .is_some_and(|n| n.ends_with(".base.ron"))
}

/// A field that a [`ScenarioPatch`] gives.
fn given<'de, D: Deserializer<'de>, T: Deserialize<'de>>(d: D) -> Result<Option<T>, D::Error> {
    T::deserialize(d).map(Some)
}

/// A scenario file resolved: the scenario, its system entries (all of them, with whether they
/// are enabled; `scenario.systems` is not used) and the files it extends, nearest first.
struct Resolved {
    scenario: Scenario,
    listed: Vec<ListedSystem>,
    bases: Vec<(String, String)>,
}

/// A RON error of `text` located in `file`.
fn ron_error(text: &str, file: &str, e: ron::error::SpannedError) -> ScenarioError {
    ScenarioError {
        file: file.into(),
        line: e.position.line,
        col: e.position.col,
        message: if e.code == ron::Error::Eof || at_end(text, e.position) {
            format!(
                "{} (the file ends before the scenario does: truncated?)",
                e.code
            )
        } else {
            e.code.to_string()
        },
    }
}

/// The text of a scenario file (UTF-8 without a byte-order mark), errors located in it.
fn read_scenario_text(path: &Path) -> Result<String, ScenarioError> {
    let file = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|e| ScenarioError {
        file: file.clone(),
        line: 0,
        col: 0,
        message: format!("cannot read: {e}"),
    })?;
    crate::output::text_of(&bytes).map_err(|e| {
        let (line, message) = e.split_once(": ").unwrap_or(("0", &e));
        ScenarioError {
            file,
            line: line.parse().unwrap_or(0),
            col: 1,
            message: message.to_string(),
        }
    })
}

/// Resolves scenario `text` of `file` in directory `dir`; `chain` holds the files that extend
/// it (a file that extends itself, directly or not, is an error).
fn resolve(
    text: &str,
    file: &str,
    dir: &Path,
    registry: &Arc<Registry>,
    chain: &mut Vec<PathBuf>,
) -> Result<Resolved, ScenarioError> {
    DISABLED.with(|d| d.borrow_mut().clear());
    let plain = with_registry(registry, || {
        ron::Options::default().from_str::<Scenario>(text)
    });
    let patch = match plain {
        Ok(mut scenario) => {
            let disabled = DISABLED.with(|d| d.take());
            let enabled = std::mem::take(&mut scenario.systems);
            let mut listed: Vec<ListedSystem> = enabled
                .into_iter()
                .map(|entry| ListedSystem {
                    entry,
                    enabled: true,
                })
                .collect();
            for (k, (before, entry)) in disabled.into_iter().enumerate() {
                listed.insert(
                    before + k,
                    ListedSystem {
                        entry,
                        enabled: false,
                    },
                );
            }
            return Ok(Resolved {
                scenario,
                listed,
                bases: Vec::new(),
            });
        }
        Err(e) if matches!(&e.code, ron::Error::NoSuchStructField { found, .. } if found == "extends") => {
            with_registry(registry, || {
                ron::Options::default().from_str::<ScenarioPatch>(text)
            })
            .map_err(|e| ron_error(text, file, e))?
        }
        Err(e) => return Err(ron_error(text, file, e)),
    };
    let path = dir.join(&patch.extends);
    let at_extends = |message: String| {
        let (line, col) = text
            .lines()
            .enumerate()
            .find_map(|(k, l)| l.find("extends").map(|c| (k + 1, c + 1)))
            .unwrap_or((0, 0));
        ScenarioError {
            file: file.into(),
            line,
            col,
            message,
        }
    };
    let canonical = std::fs::canonicalize(&path).unwrap_or_else(|_| path.clone());
    if chain.contains(&canonical) {
        return Err(at_extends(format!(
            "extends {}, which extends this file: a scenario cannot extend itself",
            path.display()
        )));
    }
    if !path.is_file() {
        return Err(at_extends(format!(
            "extends {}, which does not exist (the path is relative to this file)",
            path.display()
        )));
    }
    let base_text = read_scenario_text(&path)?;
    let base_file = path.display().to_string();
    chain.push(canonical);
    let base_dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
    let mut base = resolve(&base_text, &base_file, &base_dir, registry, chain)?;
    chain.pop();
    // A relative particle file of the base is relative to the base's folder.
    if let ParticleSource::Csv { path: csv, .. } = &mut base.scenario.particles
        && csv.is_relative()
    {
        *csv = patch.extends.parent().unwrap_or(Path::new("")).join(&*csv);
    }
    let s = &mut base.scenario;
    macro_rules! replace {
        ($($field:ident),*) => {$(
            if let Some(v) = patch.$field {
                s.$field = v;
            }
        )*};
    }
    replace!(
        version,
        name,
        seed,
        dimension,
        column,
        materials,
        species,
        walls,
        particles,
        time_step,
        duration,
        stop_when,
        stiffness_factor,
        output,
        checks
    );
    for slot in patch.systems {
        match base
            .listed
            .iter_mut()
            .find(|l| l.entry.name == slot.entry.name)
        {
            Some(l) => {
                if let Some(every) = slot.every {
                    l.entry.every = every;
                }
                if let Some(params) = slot.params {
                    l.entry.params = params;
                }
                if let Some(enabled) = slot.enabled {
                    l.enabled = enabled;
                }
            }
            None => {
                let (entry, enabled) = slot.complete();
                base.listed.push(ListedSystem { entry, enabled });
            }
        }
    }
    base.bases.insert(0, (base_file, base_text));
    Ok(base)
}

impl Scenario {
    /// Reads and validates a scenario file (and the files it `extends`).
    pub fn load(path: &Path, registry: &Arc<Registry>) -> Result<LoadedScenario, ScenarioError> {
        let text = read_scenario_text(path)?;
        let base_dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
        Self::parse(&text, &path.display().to_string(), base_dir, registry)
    }

    /// Parses and validates scenario text; `file` names it in errors, relative paths (of
    /// `extends` and the particle file) are relative to `base_dir`.
    pub fn parse(
        text: &str,
        file: &str,
        base_dir: PathBuf,
        registry: &Arc<Registry>,
    ) -> Result<LoadedScenario, ScenarioError> {
        let own =
            std::fs::canonicalize(base_dir.join(Path::new(file).file_name().unwrap_or_default()))
                .ok();
        let r = resolve(
            text,
            file,
            &base_dir,
            registry,
            &mut own.into_iter().collect(),
        )?;
        let mut scenario = r.scenario;
        let mut disabled = Vec::new();
        for l in r.listed {
            if l.enabled {
                scenario.systems.push(l.entry);
            } else {
                disabled.push((scenario.systems.len(), l.entry));
            }
        }
        let loaded = LoadedScenario {
            scenario,
            base_dir,
            file: file.into(),
            text: text.into(),
            bases: r.bases,
            disabled,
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
    /// The scenario with its particles read from the CSV `state` (a run's snapshot or
    /// `final_state.csv`: positions, radii, species, velocities, spins and charges) instead of
    /// its own `particles`; a relative `state` is relative to the working directory.
    pub fn with_particles_from(mut self, state: &Path) -> Result<Self, ScenarioError> {
        let path = std::path::absolute(state).map_err(|e| ScenarioError {
            file: state.display().to_string(),
            line: 0,
            col: 0,
            message: format!("cannot resolve the path: {e}"),
        })?;
        self.scenario.particles = ParticleSource::Csv {
            path,
            species: None,
        };
        Ok(self)
    }

    /// Error at the first occurrence of `needle` in the text, else in the files it extends,
    /// nearest first (line 0 of the file if absent from all).
    pub fn error_at(&self, needle: &str, message: String) -> ScenarioError {
        let find = |text: &str| {
            text.lines()
                .enumerate()
                .filter(|(_, l)| !l.trim_start().starts_with("//"))
                .find_map(|(k, l)| l.find(needle).map(|c| (k + 1, c + 1)))
        };
        let (file, (line, col)) = std::iter::once((&self.file, &self.text))
            .chain(self.bases.iter().map(|(f, t)| (f, t)))
            .find_map(|(f, t)| Some((f, find(t)?)))
            .unwrap_or((&self.file, (0, 0)));
        ScenarioError {
            file: file.clone(),
            line,
            col,
            message,
        }
    }

    /// Turns system `name` on: the entry listed with `enabled: false` (its period and
    /// parameters, at its place in the list), else a new entry with the default parameters,
    /// run every step, at the end of the list.
    pub fn enable(&mut self, name: &str, registry: &Registry) -> Result<(), String> {
        let systems = &mut self.scenario.systems;
        if systems.iter().any(|s| s.name == name) {
            return Ok(());
        }
        match self.disabled.iter().position(|(_, e)| e.name == name) {
            Some(k) => {
                let (at, entry) = self.disabled.remove(k);
                systems.insert(at, entry);
                for (later, _) in &mut self.disabled {
                    if *later >= at {
                        *later += 1;
                    }
                }
            }
            None => {
                let entry = registry.get(name).ok_or_else(|| {
                    format!(
                        "--enable {name}: unknown system; known systems: {}",
                        registry.names().join(", ")
                    )
                })?;
                systems.push(SystemEntry {
                    name: entry.name.to_string(),
                    every: 1,
                    params: (entry.default)(),
                });
            }
        }
        Ok(())
    }

    /// Turns system `name` off (every entry of that name); `--enable` puts it back.
    pub fn disable(&mut self, name: &str) -> Result<(), String> {
        let systems = &mut self.scenario.systems;
        if !systems.iter().any(|s| s.name == name) {
            return Err(format!(
                "--disable {name}: the scenario runs no system `{name}` (it runs {})",
                systems
                    .iter()
                    .map(|s| s.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            ));
        }
        while let Some(at) = systems.iter().position(|s| s.name == name) {
            let entry = systems.remove(at);
            for (later, _) in &mut self.disabled {
                if *later > at {
                    *later -= 1;
                }
            }
            self.disabled.push((at, entry));
        }
        Ok(())
    }

    /// Error at the line of field `key` whose value is not finite: the first line holding `key`
    /// and a non-finite spelling (`inf`, `NaN`, an exponent beyond f64), else the first with `key`.
    fn error_at_non_finite(&self, key: &str, message: String) -> ScenarioError {
        let looks_non_finite = |rest: &str| {
            let lower = rest.to_ascii_lowercase();
            lower.contains("inf")
                || lower.contains("nan")
                || lower
                    .split(|c: char| !(c.is_ascii_alphanumeric() || "+-.".contains(c)))
                    .any(|w| w.parse::<f64>().is_ok_and(|x| x.is_infinite()))
        };
        let found = self
            .text
            .lines()
            .enumerate()
            .filter(|(_, l)| !l.trim_start().starts_with("//"))
            .find_map(|(k, l)| {
                l.find(key)
                    .filter(|&c| looks_non_finite(&l[c..]))
                    .map(|c| (k + 1, c + 1))
            });
        match found {
            Some((line, col)) => ScenarioError {
                file: self.file.clone(),
                line,
                col,
                message,
            },
            None => self.error_at(key, message),
        }
    }

    /// Checks what the grammar alone cannot: that every number is finite, ranges, references,
    /// duplicate names, system prerequisites, the time step against the contact times of the
    /// materials where contacts are computed ([`time_step_figures`]), the insertion count against what the region can hold
    /// ([`insertion_capacity`]) and the particle and gas-cell counts against the memory.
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
        if let Some((path, value)) = first_non_finite(s) {
            // The field to look for: the last named one (`time_step` of `time_step.0`).
            let key = path
                .rsplit('.')
                .find(|k| k.parse::<usize>().is_err())
                .unwrap_or(&path)
                .to_string();
            return Err(self.error_at_non_finite(
                &key,
                format!("`{path}` is {value}: every number must be finite"),
            ));
        }
        let positive = |x: f64| x > 0.0 && x.is_finite();
        let c = &s.column;
        check(
            positive(c.width) && positive(c.height) && positive(c.depth),
            "column",
            "column width, height and depth must be > 0 [m]".into(),
        )?;
        for (k, m) in s.materials.iter().enumerate() {
            let at = format!("\"{}\"", m.name);
            check(
                s.materials[..k].iter().all(|o| o.name != m.name),
                &at,
                format!(
                    "material `{}` is defined twice (names must be unique)",
                    m.name
                ),
            )?;
            check(
                positive(m.youngs_modulus),
                &at,
                format!("material {}: youngs_modulus must be > 0 [Pa]", m.name),
            )?;
            check(
                m.poisson_ratio > -1.0 && m.poisson_ratio < 0.5,
                &at,
                format!("material {}: poisson_ratio must be in (-1, 0.5)", m.name),
            )?;
            check(
                positive(m.density),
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
        for (k, sp) in s.species.iter().enumerate() {
            let at = format!("\"{}\"", sp.name);
            check(
                s.species[..k].iter().all(|o| o.name != sp.name),
                &at,
                format!(
                    "species `{}` is defined twice (names must be unique)",
                    sp.name
                ),
            )?;
            check(
                material_exists(&sp.material),
                &format!("\"{}\"", sp.material),
                format!("species {}: unknown material `{}`", sp.name, sp.material),
            )?;
            check(
                positive(sp.radius),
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
        check(
            s.checks.max_overlap > 0.0 && s.checks.max_overlap <= 1.0,
            "max_overlap",
            "checks: max_overlap must be in (0, 1] (a fraction of the smaller radius)".into(),
        )?;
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
                let inside = region.min.0 >= 0.0
                    && region.min.1 >= 0.0
                    && region.max.0 <= c.width
                    && region.max.1 <= c.height
                    && (s.dimension == DimensionSpec::Quasi2d
                        || (region.min.2 >= 0.0 && region.max.2 <= c.depth));
                check(
                    inside,
                    "region",
                    format!(
                        "particles: the insertion region must lie inside the column [0, {:e}] x [0, {:e}]{} m",
                        c.width,
                        c.height,
                        if s.dimension == DimensionSpec::ThreeD {
                            format!(" x [0, {:e}]", c.depth)
                        } else {
                            String::new()
                        }
                    ),
                )?;
                let capacity = insertion_capacity(s, region);
                check(
                    (*count as f64) <= capacity,
                    "count",
                    format!(
                        "particles: count {count} is more than the insertion region holds: about {:.0} particles of these species by random placement (jamming at {} of its {})",
                        capacity.floor(),
                        if s.dimension == DimensionSpec::Quasi2d {
                            "0.547"
                        } else {
                            "0.38"
                        },
                        if s.dimension == DimensionSpec::Quasi2d {
                            "area"
                        } else {
                            "volume"
                        }
                    ),
                )?;
                if let Some(limit) = memory_limit(BYTES_PER_PARTICLE) {
                    check(
                        (*count as u64) <= limit,
                        "count",
                        format!(
                            "particles: count {count} needs about {:.1} GB ({} bytes a particle), more than half of the {:.1} GB of memory available",
                            *count as f64 * BYTES_PER_PARTICLE as f64 / 1e9,
                            BYTES_PER_PARTICLE,
                            available_memory().unwrap_or(0) as f64 / 1e9
                        ),
                    )?;
                }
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
                positive(dt),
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
            positive(s.duration),
            "duration",
            "duration must be > 0 [s]".into(),
        )?;
        check(
            s.stiffness_factor > 0.0 && s.stiffness_factor <= 1.0,
            "stiffness_factor",
            "stiffness_factor must be in (0, 1]".into(),
        )?;
        // The contact times bound the time step only where contacts are computed.
        let contacts = s.system("hertz_mindlin").is_some();
        let figures = time_step_figures(s);
        check(
            !contacts || figures.rayleigh_fraction <= MAX_RAYLEIGH_FRACTION,
            "time_step",
            format!(
                "time_step: dt = {:.3e} s is {:.3} of the Rayleigh time step {:.3e} s of species {} (at the dynamics' stiffness); at most {MAX_RAYLEIGH_FRACTION} is accepted, 0.3 or less is usual",
                figures.dt, figures.rayleigh_fraction, figures.rayleigh, figures.rayleigh_species
            ),
        )?;
        check(
            !contacts || figures.steps_per_contact >= MIN_STEPS_PER_CONTACT,
            "time_step",
            format!(
                "time_step: dt = {:.3e} s resolves the shortest contact ({}, Hertz contact time {:.3e} s at the free-fall impact speed {:.3} m/s over the column height) in {:.2} steps; at least {MIN_STEPS_PER_CONTACT} are needed (10 or more are usual)",
                figures.dt,
                figures.contact,
                figures.contact_time,
                figures.impact_speed,
                figures.steps_per_contact
            ),
        )?;
        for (k, sys) in s.systems.iter().enumerate() {
            check(
                sys.params.repeatable() || s.systems[..k].iter().all(|o| o.name != sys.name),
                &format!("\"{}\"", sys.name),
                format!(
                    "system `{}` is listed twice (it may be listed once)",
                    sys.name
                ),
            )?;
            for req in sys.params.requires() {
                check(
                    s.systems
                        .iter()
                        .any(|o| o.name == *req || o.params.provides().contains(req)),
                    &format!("\"{}\"", sys.name),
                    format!(
                        "system `{}` needs system `{req}` (or one that stands in for it) in the same scenario",
                        sys.name
                    ),
                )?;
            }
            let integrators = s.systems[..=k]
                .iter()
                .filter(|o| o.params.step() == triboflow_systems::StepSet::Integration)
                .count();
            check(
                sys.params.step() != triboflow_systems::StepSet::Integration || integrators == 1,
                &format!("\"{}\"", sys.name),
                format!(
                    "system `{}` is a second integrator: a scenario lists one system of the integration phase (each advances every particle)",
                    sys.name
                ),
            )?;
            if let Some(gas) = sys.params::<triboflow_systems::gas::GasParams>() {
                let (nx, ny, nz) = gas.cells;
                let cells = (nx as f64) * (ny as f64) * (nz as f64);
                if let Some(limit) = memory_limit(BYTES_PER_GAS_CELL) {
                    check(
                        cells <= limit as f64,
                        "cells",
                        format!(
                            "gas: {nx} x {ny} x {nz} cells need about {:.1} GB ({BYTES_PER_GAS_CELL} bytes a cell), more than half of the {:.1} GB of memory available",
                            cells * BYTES_PER_GAS_CELL as f64 / 1e9,
                            available_memory().unwrap_or(0) as f64 / 1e9
                        ),
                    )?;
                }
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

    /// Warnings about a valid scenario: a time step above 0.3 of the Rayleigh time step
    /// ([`WARN_RAYLEIGH_FRACTION`]) in a scenario with contacts (`hertz_mindlin`).
    pub fn warnings(&self) -> Vec<String> {
        let f = time_step_figures(&self.scenario);
        let mut out = vec![];
        if self.scenario.system("hertz_mindlin").is_some()
            && f.rayleigh_fraction > WARN_RAYLEIGH_FRACTION
        {
            out.push(format!(
                "{}: time_step: dt = {:.3e} s is {:.3} of the Rayleigh time step {:.3e} s of species {}; 0.3 or less is usual",
                self.file, f.dt, f.rayleigh_fraction, f.rayleigh, f.rayleigh_species
            ));
        }
        out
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

/// True when `position` lies after the last character of `text` that is not white space or in
/// a `//` comment line (a parse error there means the text ended too soon).
fn at_end(text: &str, position: ron::error::Position) -> bool {
    let last = text
        .lines()
        .enumerate()
        .filter(|(_, l)| {
            let t = l.trim();
            !t.is_empty() && !t.starts_with("//")
        })
        .last();
    match last {
        None => true,
        Some((k, l)) => {
            position.line > k + 1
                || (position.line == k + 1 && position.col > l.trim_end().chars().count())
        }
    }
}

/// A time step above this fraction of the Rayleigh time step is refused.
pub const MAX_RAYLEIGH_FRACTION: f64 = 1.0;
/// A time step above this fraction of the Rayleigh time step gets a warning. The usual 0.3,
/// with 1 % room: the paper's Fixed(3.4e-8) s is 0.3025 of its Rayleigh step.
pub const WARN_RAYLEIGH_FRACTION: f64 = 0.3 * 1.01;
/// A time step that resolves the shortest Hertz contact at the free-fall impact speed in fewer
/// steps than this is refused (the leapfrog is unstable on a spring below pi/2 steps per contact
/// and loses the contact's energy balance well before).
pub const MIN_STEPS_PER_CONTACT: f64 = 3.0;
/// Memory estimate of one particle (state, entity, neighbour and Coulomb lists, held forces)
/// \[bytes\], generous: the 2500-particle reference bed needs well under this.
pub const BYTES_PER_PARTICLE: u64 = 4096;
/// Memory estimate of one gas cell (about 40 cell and face arrays of f64 and the solver's work
/// arrays) \[bytes\].
pub const BYTES_PER_GAS_CELL: u64 = 1024;

/// The time step of a scenario and what it is measured against.
#[derive(Clone, Debug, PartialEq)]
pub struct TimeStepFigures {
    /// dt \[s\] (as the simulation uses it).
    pub dt: f64,
    /// The smallest Rayleigh time step of the species \[s\], and whose it is.
    pub rayleigh: f64,
    pub rayleigh_species: String,
    /// dt / `rayleigh` [-].
    pub rayleigh_fraction: f64,
    /// Free-fall impact speed over the column height, sqrt(2 g H), g = 9.81 m/s^2 [m/s].
    pub impact_speed: f64,
    /// The shortest Hertz contact time at `impact_speed` \[s\] over every species pair and
    /// species-wall pair ([`crate::health::shortest_contact_time`]), and which contact it is.
    pub contact_time: f64,
    pub contact: String,
    /// `contact_time` / dt [-].
    pub steps_per_contact: f64,
}

/// A scenario material at the dynamics' stiffness (Young's modulus x `stiffness_factor`), as the
/// simulation builds it; `None` for an unknown name.
pub fn dynamics_material(s: &Scenario, name: &str) -> Option<triboflow_systems::state::Material> {
    s.materials
        .iter()
        .find(|m| m.name == name)
        .map(|m| triboflow_systems::state::Material {
            name: m.name.clone(),
            youngs_modulus: m.youngs_modulus * s.stiffness_factor,
            poisson_ratio: m.poisson_ratio,
            density: m.density,
            friction: m.friction,
            work_function: m.work_function,
        })
}

/// The species table of a scenario at the dynamics' stiffness (species of unknown materials
/// left out).
pub fn dynamics_species(s: &Scenario) -> triboflow_systems::state::SpeciesTable {
    triboflow_systems::state::SpeciesTable {
        species: s
            .species
            .iter()
            .filter_map(|sp| {
                Some(triboflow_systems::state::Species {
                    name: sp.name.clone(),
                    material: dynamics_material(s, &sp.material)?,
                    radius: sp.radius,
                })
            })
            .collect(),
    }
}

/// The time step dt \[s\]: Fixed(dt), or the fraction f of the smallest species' Rayleigh time
/// step at the dynamics' stiffness, f min_s dt_R(s).
pub fn time_step(s: &Scenario, species: &triboflow_systems::state::SpeciesTable) -> f64 {
    match s.time_step {
        TimeStep::Fixed(dt) => dt,
        TimeStep::RayleighFraction(f) => {
            f * species
                .species
                .iter()
                .map(|sp| sp.material.rayleigh_time_step(sp.radius))
                .fold(f64::INFINITY, f64::min)
        }
    }
}

/// The time step of `s` against the Rayleigh and Hertz contact times of its materials.
pub fn time_step_figures(s: &Scenario) -> TimeStepFigures {
    let species = dynamics_species(s);
    let dt = time_step(s, &species);
    let (rayleigh, rayleigh_species) = species
        .species
        .iter()
        .map(|sp| (sp.material.rayleigh_time_step(sp.radius), sp.name.clone()))
        .fold((f64::INFINITY, String::new()), |a, b| {
            if b.0 < a.0 { b } else { a }
        });
    let walls: Vec<_> = s
        .walls
        .iter()
        .filter_map(|w| dynamics_material(s, &w.material))
        .collect();
    let impact_speed = (2.0 * 9.81 * s.column.height).sqrt();
    let (contact_time, contact) =
        crate::health::shortest_contact_time(&species, &walls, impact_speed)
            .unwrap_or((f64::INFINITY, String::new()));
    TimeStepFigures {
        dt,
        rayleigh,
        rayleigh_species,
        rayleigh_fraction: dt / rayleigh,
        impact_speed,
        contact_time,
        contact,
        steps_per_contact: contact_time / dt,
    }
}

/// About how many particles of the scenario's species random sequential placement puts into
/// `region` before it jams: 0.547 of its area covered by discs in quasi-2D, 0.38 of its volume
/// by spheres in 3D (the jamming coverages of random sequential adsorption), over the
/// share-weighted mean disc area pi R^2 or sphere volume (4/3) pi R^3.
pub fn insertion_capacity(s: &Scenario, region: &Region) -> f64 {
    let pi = std::f64::consts::PI;
    let (lo, hi) = (region.min, region.max);
    match s.dimension {
        DimensionSpec::Quasi2d => {
            let mean: f64 = s
                .species
                .iter()
                .map(|sp| sp.share * pi * sp.radius * sp.radius)
                .sum();
            0.547 * (hi.0 - lo.0) * (hi.1 - lo.1) / mean
        }
        DimensionSpec::ThreeD => {
            let mean: f64 = s
                .species
                .iter()
                .map(|sp| sp.share * 4.0 / 3.0 * pi * sp.radius.powi(3))
                .sum();
            0.38 * (hi.0 - lo.0) * (hi.1 - lo.1) * (hi.2 - lo.2) / mean
        }
    }
}

/// The memory available to a new process \[bytes\] (`MemAvailable` of /proc/meminfo); `None`
/// where it cannot be read.
pub fn available_memory() -> Option<u64> {
    let info = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = info.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// How many items of `bytes_each` fit into half of the available memory (`None`: unknown).
fn memory_limit(bytes_each: u64) -> Option<u64> {
    available_memory().map(|m| m / 2 / bytes_each)
}

/// The first number of the scenario (system parameters included) that is not finite, with its
/// path of field names and list indices (`materials.0.youngs_modulus`).
pub fn first_non_finite(s: &Scenario) -> Option<(String, f64)> {
    let value: ron::Value = ron::from_str(&s.to_ron()).ok()?;
    fn walk(v: &ron::Value, path: &mut Vec<String>) -> Option<(String, f64)> {
        match v {
            ron::Value::Number(n) => {
                let x = n.into_f64();
                (!x.is_finite()).then(|| (path.join("."), x))
            }
            ron::Value::Option(Some(inner)) => walk(inner, path),
            ron::Value::Seq(items) => items.iter().enumerate().find_map(|(k, item)| {
                path.push(k.to_string());
                let found = walk(item, path);
                path.pop();
                found
            }),
            ron::Value::Map(map) => map.iter().find_map(|(key, item)| {
                path.push(match key {
                    ron::Value::String(k) => k.clone(),
                    other => format!("{other:?}"),
                });
                let found = walk(item, path);
                path.pop();
                found
            }),
            _ => None,
        }
    }
    walk(&value, &mut vec![])
}
