//! The system registry: every physical effect a scenario can list, by name, with its typed
//! parameters. A plug-in is its parameter struct implementing [`SystemPlugin`] and, through
//! `#[derive(Params)]`, [`Params`] (defaults, documentation and ranges declared once, on the
//! fields); the registry deserialises it straight from the scenario file (so a wrong parameter is
//! reported at its line and column), checks its ranges and [`SystemPlugin::validate`], and
//! installs it into the world and the step schedule.

use crate::hooks::{
    MirrorSync, Observable, Observables, Persisted, Presence, Slot, SnapshotWriter, SnapshotWriters,
};
use anyhow::Result;
use bevy_ecs::prelude::*;
use bevy_ecs::schedule::{IntoScheduleConfigs, ScheduleConfigs};
use bevy_ecs::system::ScheduleSystem;
use serde::Serialize;
use serde::de::DeserializeOwned;
use std::any::Any;
use std::fmt::Debug;
use triboflow_systems::StepSet;
pub use triboflow_systems::params::{ParamDoc, Params};
use triboflow_systems::state::Clock;

/// A system that a scenario can list. The implementing type is the system's parameter struct
/// (`#[derive(Params)]`, `#[serde(default, deny_unknown_fields)]`), written in a scenario as
/// `(name: "NAME", every: k, params: (...))`; its parameters are [`Params::PARAMS`].
pub trait SystemPlugin:
    Params + Serialize + DeserializeOwned + Clone + Debug + Send + Sync + 'static
{
    /// Name in scenario files.
    const NAME: &'static str;
    /// Phase of the step the system runs in.
    const STEP: StepSet;
    /// What it does, with the equation.
    const DOC: &'static str;
    /// Systems that must be listed in the same scenario (each met by a system of that name or
    /// by one that [`SystemPlugin::PROVIDES`] it).
    const REQUIRES: &'static [&'static str] = &[];
    /// Names of other systems this one stands in for in [`SystemPlugin::REQUIRES`] (a second
    /// integrator provides `integration`: it applies every force of the step, see
    /// `triboflow_systems::forces`).
    const PROVIDES: &'static [&'static str] = &[];
    /// May a scenario list the system more than once (each entry installing its own copy)?
    /// A scenario that lists a system twice is refused unless it says so.
    const REPEATABLE: bool = false;
    /// Checks beyond the declared ranges (run after [`Params::check_ranges`]), e.g. between
    /// fields; the message names the parameter and what was expected.
    fn validate(&self) -> Result<(), String> {
        Ok(())
    }
    /// Inserts the system's resources and adds its systems to the schedule.
    fn install(&self, ctx: &mut Install) -> Result<()>;
}

/// A scenario's system entry, type-erased.
pub trait DynPlugin: erased_serde::Serialize + Debug + Send + Sync {
    fn name(&self) -> &'static str;
    fn step(&self) -> StepSet;
    fn requires(&self) -> &'static [&'static str];
    fn provides(&self) -> &'static [&'static str];
    fn repeatable(&self) -> bool;
    fn install(&self, ctx: &mut Install) -> Result<()>;
    fn clone_box(&self) -> Box<dyn DynPlugin>;
    fn as_any(&self) -> &dyn Any;
}

erased_serde::serialize_trait_object!(DynPlugin);

impl<P: SystemPlugin> DynPlugin for P {
    fn name(&self) -> &'static str {
        P::NAME
    }
    fn step(&self) -> StepSet {
        P::STEP
    }
    fn requires(&self) -> &'static [&'static str] {
        P::REQUIRES
    }
    fn provides(&self) -> &'static [&'static str] {
        P::PROVIDES
    }
    fn repeatable(&self) -> bool {
        P::REPEATABLE
    }
    fn install(&self, ctx: &mut Install) -> Result<()> {
        SystemPlugin::install(self, ctx)
    }
    fn clone_box(&self) -> Box<dyn DynPlugin> {
        Box::new(self.clone())
    }
    fn as_any(&self) -> &dyn Any {
        self
    }
}

impl Clone for Box<dyn DynPlugin> {
    fn clone(&self) -> Self {
        self.clone_box()
    }
}

type ParseFn =
    fn(&mut dyn erased_serde::Deserializer) -> Result<Box<dyn DynPlugin>, erased_serde::Error>;

/// One registered system.
#[derive(Clone)]
pub struct RegistryEntry {
    pub name: &'static str,
    pub step: StepSet,
    pub doc: &'static str,
    pub params: &'static [ParamDoc],
    pub requires: &'static [&'static str],
    pub provides: &'static [&'static str],
    pub parse: ParseFn,
    pub default: fn() -> Box<dyn DynPlugin>,
}

/// The systems a scenario may list.
#[derive(Clone, Default)]
pub struct Registry {
    entries: Vec<RegistryEntry>,
}

impl Registry {
    /// Registers `P` under `P::NAME` (replacing a system of the same name).
    pub fn register<P: SystemPlugin>(&mut self) -> &mut Self {
        fn parse<P: SystemPlugin>(
            d: &mut dyn erased_serde::Deserializer,
        ) -> Result<Box<dyn DynPlugin>, erased_serde::Error> {
            let p: P = erased_serde::deserialize(d)?;
            p.check_ranges().and_then(|()| p.validate()).map_err(|m| {
                <erased_serde::Error as serde::de::Error>::custom(format!("{}: {m}", P::NAME))
            })?;
            Ok(Box::new(p))
        }
        fn default<P: SystemPlugin>() -> Box<dyn DynPlugin> {
            Box::new(P::default())
        }
        self.entries.retain(|e| e.name != P::NAME);
        self.entries.push(RegistryEntry {
            name: P::NAME,
            step: P::STEP,
            doc: P::DOC,
            params: P::PARAMS,
            requires: P::REQUIRES,
            provides: P::PROVIDES,
            parse: parse::<P>,
            default: default::<P>,
        });
        self
    }

    pub fn get(&self, name: &str) -> Option<&RegistryEntry> {
        self.entries.iter().find(|e| e.name == name)
    }

    pub fn entries(&self) -> &[RegistryEntry] {
        &self.entries
    }

    pub fn names(&self) -> Vec<&'static str> {
        self.entries.iter().map(|e| e.name).collect()
    }

    /// The entries in step order, then by name.
    fn sorted(&self) -> Vec<&RegistryEntry> {
        let mut entries: Vec<_> = self.entries.iter().collect();
        entries.sort_by_key(|e| (e.step, e.name));
        entries
    }

    /// Human-readable list of every system with, per parameter, its name, unit, default, range
    /// and doc (`triboflow systems`).
    pub fn describe(&self) -> String {
        let mut out = String::new();
        for e in self.sorted() {
            out += &format!("{}  [{}]\n", e.name, e.step.label());
            for line in e.doc.lines() {
                out += &format!("    {}\n", line.trim());
            }
            if !e.requires.is_empty() {
                out += &format!("    requires: {}\n", e.requires.join(", "));
            }
            if !e.provides.is_empty() {
                out += &format!("    stands in for: {}\n", e.provides.join(", "));
            }
            for (p, default) in e.params.iter().zip(e.defaults()) {
                let range = if p.range.is_empty() {
                    String::new()
                } else {
                    format!(", range {}", p.range)
                };
                out += &format!("    {} [{}], default {default}{range}\n", p.name, p.unit);
                out += &format!("        {}\n", p.doc);
            }
            out += "\n";
        }
        out
    }

    /// The same as [`Registry::describe`] as Markdown: a section and a parameter table per
    /// system (`triboflow systems --markdown`, docs/systems.md).
    pub fn markdown(&self) -> String {
        let cell = |s: &str| s.replace('|', "\\|");
        let mut out = String::from(
            "# Systems\n\n\
             The systems a scenario can list, in step order, with their parameters: written by\n\
             `triboflow systems --markdown` from the parameter declarations (do not edit; a test\n\
             compares this file with the command's output).\n",
        );
        for e in self.sorted() {
            out += &format!("\n## `{}`\n\n", e.name);
            out += &format!("Phase: {}.", e.step.label());
            if !e.requires.is_empty() {
                out += &format!(" Requires: {}.", e.requires.join(", "));
            }
            if !e.provides.is_empty() {
                out += &format!(" Stands in for: {}.", e.provides.join(", "));
            }
            out += "\n\n";
            let doc: Vec<_> = e.doc.lines().map(str::trim).collect();
            out += &doc.join("\n");
            out += "\n";
            if e.params.is_empty() {
                out += "\nNo parameters.\n";
                continue;
            }
            out += "\n| parameter | unit | default | range | meaning |\n|---|---|---|---|---|\n";
            for (p, default) in e.params.iter().zip(e.defaults()) {
                out += &format!(
                    "| `{}` | {} | `{}` | {} | {} |\n",
                    p.name,
                    cell(p.unit),
                    cell(&default),
                    cell(p.range),
                    cell(p.doc)
                );
            }
        }
        out
    }

    /// What is missing from the parameter declarations: a parameter without a doc or a unit, or
    /// a list of names that is not the list of fields of the default serialised to RON (a
    /// renamed or skipped field). Empty when every system is complete.
    pub fn undocumented(&self) -> Vec<String> {
        let mut missing = Vec::new();
        for e in self.sorted() {
            for p in e.params {
                if p.doc.trim().is_empty() || p.unit.trim().is_empty() {
                    missing.push(format!("{}: `{}` has no doc or no unit", e.name, p.name));
                }
            }
            let names: Vec<_> = e.params.iter().map(|p| p.name.to_string()).collect();
            let fields: Vec<_> = e.default_fields().into_iter().map(|(n, _)| n).collect();
            if names != fields {
                missing.push(format!(
                    "{}: parameters {names:?}, but the default's fields are {fields:?}",
                    e.name
                ));
            }
        }
        missing
    }
}

impl RegistryEntry {
    /// (name, value) of every field of the default parameters, in RON.
    fn default_fields(&self) -> Vec<(String, String)> {
        let text = ron::to_string(&*(self.default)()).unwrap_or_default();
        top_level_fields(&text)
    }

    /// The default of each parameter as text: the source text of its `default` expression, else
    /// the value of the default parameters in RON.
    fn defaults(&self) -> Vec<String> {
        let values = self.default_fields();
        self.params
            .iter()
            .map(|p| match p.default {
                "" => values
                    .iter()
                    .find(|(n, _)| n == p.name)
                    .map_or_else(|| "-".into(), |(_, v)| v.clone()),
                d => d.to_string(),
            })
            .collect()
    }
}

/// The `name:value` pairs of a RON struct `(a:1,b:Radii(2.0),c:"x,y")`, split at its top-level
/// commas.
fn top_level_fields(text: &str) -> Vec<(String, String)> {
    let Some(inner) = text.strip_prefix('(').and_then(|t| t.strip_suffix(')')) else {
        return Vec::new();
    };
    let (mut fields, mut depth, mut quoted, mut escaped, mut start) =
        (Vec::new(), 0i32, false, false, 0);
    let mut push = |part: &str| {
        if let Some((name, value)) = part.split_once(':') {
            fields.push((name.trim().to_string(), value.trim().to_string()));
        }
    };
    for (i, c) in inner.char_indices() {
        match c {
            _ if escaped => escaped = false,
            '\\' if quoted => escaped = true,
            '"' => quoted = !quoted,
            _ if quoted => {}
            '(' | '[' | '{' => depth += 1,
            ')' | ']' | '}' => depth -= 1,
            ',' if depth == 0 => {
                push(&inner[start..i]);
                start = i + 1;
            }
            _ => {}
        }
    }
    push(&inner[start..]);
    fields
}

/// Run condition: true on every `k`-th DEM step.
pub fn every_k_steps(k: u64) -> impl FnMut(Res<Clock>) -> bool + Clone {
    move |clock: Res<Clock>| clock.step.is_multiple_of(k)
}

/// What a plug-in's `install` gets: the world and its place in the step schedule.
pub struct Install<'a> {
    pub world: &'a mut World,
    pub(crate) schedule: &'a mut Schedule,
    pub(crate) slot: Slot,
    pub(crate) every: u64,
}

impl Install<'_> {
    /// The entry's period in DEM steps.
    pub fn every(&self) -> u64 {
        self.every
    }

    /// Adds `system` in this entry's slot, running every `every` steps.
    pub fn add_system<M>(&mut self, system: impl IntoScheduleConfigs<ScheduleSystem, M>) {
        let configs: ScheduleConfigs<ScheduleSystem> = system.into_configs().in_set(self.slot);
        if self.every > 1 {
            self.schedule
                .add_systems(configs.run_if(every_k_steps(self.every)));
        } else {
            self.schedule.add_systems(configs);
        }
    }

    /// Adds a system written over ECS components (e.g. `Query<(&Charge, &mut Force)>`), running
    /// every `every` steps: the particle components are refreshed from the arrays before it, and
    /// its `Force`/`Torque` are copied back after it. Costs a gather and a scatter per run; the
    /// array resources (`ResMut<Particles>`) are the fast path.
    pub fn add_component_system<M>(&mut self, system: impl IntoScheduleConfigs<ScheduleSystem, M>) {
        use triboflow_systems::components::{apply_component_forces, sync_particle_components};
        self.add_system((sync_particle_components, system, apply_component_forces).chain());
    }

    /// Adds `system` in this entry's slot, running on every step.
    pub fn add_system_each_step<M>(&mut self, system: impl IntoScheduleConfigs<ScheduleSystem, M>) {
        self.schedule
            .add_systems(system.into_configs().in_set(self.slot));
    }

    /// Adds a column to timeseries.csv, evaluated at every diagnostics sample.
    pub fn add_observable(
        &mut self,
        column: impl Into<String>,
        f: impl Fn(&World) -> f64 + Send + Sync + 'static,
    ) {
        self.world
            .resource_mut::<Observables>()
            .0
            .push(Observable::value(column, f));
    }

    /// Adds a column holding the rate of change d(column)/dt of an earlier column.
    pub fn add_rate_observable(&mut self, column: impl Into<String>, of: impl Into<String>) {
        self.world
            .resource_mut::<Observables>()
            .0
            .push(Observable::rate(column, of));
    }

    /// Declares a resource that checkpoints must carry.
    pub fn persist<R: Resource + Serialize + DeserializeOwned>(&mut self, name: &'static str) {
        self.world.resource_mut::<Persisted>().add::<R>(name);
    }

    /// [`Install::persist`] for a resource that checkpoints written before it existed lack: a
    /// resume from one keeps the installed value.
    pub fn persist_optional<R: Resource + Serialize + DeserializeOwned>(
        &mut self,
        name: &'static str,
    ) {
        self.world
            .resource_mut::<Persisted>()
            .add_with::<R>(name, Presence::Optional);
    }

    /// Registers a writer of extra snapshot files (called with the run directory and the step at
    /// every particle snapshot).
    pub fn add_snapshot_writer(&mut self, f: SnapshotWriter) {
        self.world.resource_mut::<SnapshotWriters>().0.push(f);
    }

    /// Registers a function that refreshes entity components from dense state at each sample.
    pub fn add_mirror_sync(&mut self, f: fn(&mut World)) {
        self.world.resource_mut::<MirrorSync>().0.push(f);
    }
}
