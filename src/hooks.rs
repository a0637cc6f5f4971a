//! What plug-ins add to a run at install ([`crate::registry::Install`]): the columns of
//! timeseries.csv ([`Observables`], sampled by [`sample`]), snapshot writers, entity-mirror
//! refreshers, the resources a checkpoint carries ([`Persisted`]), and each entry's place in the
//! step ([`Slot`]). The simulation owns these resources; the registry and the plug-ins only add
//! to them, so neither depends on the simulation.

use crate::checkpoint::Encoding;
use anyhow::Result;
use bevy_ecs::prelude::{Mut, Resource, SystemSet, World};
use serde::Serialize;
use serde::de::DeserializeOwned;
use std::collections::BTreeMap;
use triboflow_systems::state::Clock;

/// The place of scenario entry k in the step (entries are chained in their sorted order).
#[derive(SystemSet, Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Slot(pub usize);

/// A column of timeseries.csv.
pub struct Observable {
    pub column: String,
    kind: ObservableKind,
}

enum ObservableKind {
    Value(Box<dyn Fn(&World) -> f64 + Send + Sync>),
    /// d(column)/dt between consecutive samples.
    RateOf(String),
}

impl Observable {
    pub fn value(
        column: impl Into<String>,
        f: impl Fn(&World) -> f64 + Send + Sync + 'static,
    ) -> Self {
        Observable {
            column: column.into(),
            kind: ObservableKind::Value(Box::new(f)),
        }
    }
    pub fn rate(column: impl Into<String>, of: impl Into<String>) -> Self {
        Observable {
            column: column.into(),
            kind: ObservableKind::RateOf(of.into()),
        }
    }
}

/// The columns of timeseries.csv after `time`, in order.
#[derive(Resource, Default)]
pub struct Observables(pub Vec<Observable>);

/// Writes a plug-in's part of a snapshot: `(world, run directory, step)`.
pub type SnapshotWriter = fn(&World, &std::path::Path, u64) -> Result<()>;

/// The plug-ins' snapshot writers, called at every particle snapshot.
#[derive(Resource, Default)]
pub struct SnapshotWriters(pub Vec<SnapshotWriter>);

/// Functions that refresh entity components from the dense state (called at each sample).
#[derive(Resource, Default)]
pub struct MirrorSync(pub Vec<fn(&mut World)>);

/// The sampled time series (header and rows), kept in memory so that checkpoints carry it.
#[derive(Resource, Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TimeSeries {
    pub header: Vec<String>,
    pub rows: Vec<Vec<f64>>,
}

/// Encodes a persisted resource of the world.
pub type SaveFn = fn(&World) -> Result<Vec<u8>>;
/// Decodes a persisted resource into the world.
pub type LoadFn = fn(&mut World, &[u8], Encoding) -> Result<()>;

/// Resources that a checkpoint carries, by name, and whether a checkpoint may lack one (a
/// resource added after checkpoints of its system were written: it keeps its installed value).
#[derive(Resource, Default)]
pub struct Persisted(pub BTreeMap<&'static str, (SaveFn, LoadFn, Presence)>);

/// Whether a checkpoint must carry a persisted resource.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Presence {
    Required,
    /// Absent from the checkpoints of older versions: a resume keeps the installed value.
    Optional,
}

impl Persisted {
    pub fn add<R: Resource + Serialize + DeserializeOwned>(&mut self, name: &'static str) {
        self.add_with::<R>(name, Presence::Required);
    }

    pub fn add_with<R: Resource + Serialize + DeserializeOwned>(
        &mut self,
        name: &'static str,
        presence: Presence,
    ) {
        fn save<R: Resource + Serialize>(w: &World) -> Result<Vec<u8>> {
            Encoding::encode(w.resource::<R>())
        }
        fn load<R: Resource + DeserializeOwned>(
            w: &mut World,
            bytes: &[u8],
            encoding: Encoding,
        ) -> Result<()> {
            w.insert_resource(encoding.decode::<R>(bytes)?);
            Ok(())
        }
        self.0.insert(name, (save::<R>, load::<R>, presence));
    }
}

/// Samples one row of the time series (the `diagnostics` system, at the end of a step, so the
/// state is that of t = (step + 1) dt): evaluates every observable and refreshes the entity mirror.
pub fn sample(world: &mut World) {
    let syncs = world.resource::<MirrorSync>().0.clone();
    triboflow_systems::components::sync_particle_components(world);
    triboflow_systems::components::sync_contact_history(world);
    for f in syncs {
        f(world);
    }
    let clock = *world.resource::<Clock>();
    let time = (clock.step + 1) as f64 * clock.dt;
    world.resource_scope(|world, obs: Mut<Observables>| {
        let ts = world.resource::<TimeSeries>();
        let previous = ts.rows.last().cloned();
        let header = ts.header.clone();
        let mut row = vec![time];
        for o in &obs.0 {
            let v = match &o.kind {
                ObservableKind::Value(f) => f(world),
                ObservableKind::RateOf(of) => {
                    let k = header
                        .iter()
                        .position(|c| c == of)
                        .expect("rate of an earlier column");
                    match &previous {
                        Some(prev) if time > prev[0] => (row[k] - prev[k]) / (time - prev[0]),
                        _ => 0.0,
                    }
                }
            };
            row.push(v);
        }
        world.resource_mut::<TimeSeries>().rows.push(row);
    });
}
