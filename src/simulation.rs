//! A simulation: the ECS world built from a scenario and its step schedule.

use crate::checkpoint::{Encoding, State};
pub use crate::hooks::{
    LoadFn, MirrorSync, Observable, Observables, Persisted, Presence, Slot, SnapshotWriter,
    SnapshotWriters, TimeSeries, sample,
};
use crate::registry::Install;
use crate::scenario::{DimensionSpec, LoadedScenario, ParticleSource, Scenario, Side};
use anyhow::{Context, Result, bail};
use bevy_ecs::prelude::{ResMut, Resource, Schedule, World};
use bevy_ecs::schedule::{IntoScheduleConfigs, ScheduleLabel, SingleThreadedExecutor};
use glam::DVec3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::PathBuf;
use std::time::Instant;
use triboflow_systems::StepSet;
use triboflow_systems::components::spawn_entities;
use triboflow_systems::neighbour::NeighbourList;
use triboflow_systems::renumber::track;
use triboflow_systems::state::*;

/// The schedule of one DEM step.
#[derive(ScheduleLabel, Debug, Clone, PartialEq, Eq, Hash)]
pub struct DemStep;

/// The order of a scenario's entries in the step: by step phase, in file order within a phase.
fn entry_order(s: &Scenario) -> Vec<usize> {
    let mut order: Vec<usize> = (0..s.systems.len()).collect();
    order.sort_by_key(|&k| s.systems[k].params.step());
    order
}

/// Wall time spent in each scenario entry's slot of the step since [`Simulation::profile_steps`]
/// (or the last [`StepProfile::reset`]), including its parallel fork and join.
#[derive(Resource)]
pub struct StepProfile {
    /// Entry names in step order.
    pub names: Vec<String>,
    /// Seconds per entry, and last the time outside the schedule (between steps).
    pub seconds: Vec<f64>,
    last: Instant,
}

impl StepProfile {
    fn stamp(&mut self, bucket: usize) {
        let now = Instant::now();
        self.seconds[bucket] += (now - self.last).as_secs_f64();
        self.last = now;
    }

    pub fn reset(&mut self) {
        self.seconds.iter_mut().for_each(|s| *s = 0.0);
        self.last = Instant::now();
    }

    /// `name share%` per entry, and the time between steps, on one line.
    pub fn summary(&self) -> String {
        let total: f64 = self.seconds.iter().sum();
        self.names
            .iter()
            .map(String::as_str)
            .chain(["(between steps)"])
            .zip(&self.seconds)
            .map(|(name, s)| format!("{name} {:.1}%", 100.0 * s / total.max(f64::MIN_POSITIVE)))
            .collect::<Vec<_>>()
            .join(", ")
    }
}

/// A world and its step, ready to run.
pub struct Simulation {
    pub world: World,
    pub schedule: Schedule,
    pub scenario: Scenario,
}

impl Simulation {
    /// Builds the world (species, walls, particles, resources) and installs the scenario's
    /// systems in step order.
    pub fn new(loaded: &LoadedScenario) -> Result<Self> {
        Self::build(loaded, None)
    }

    /// Rebuilds the simulation of a checkpoint: the world of the scenario with every persisted
    /// resource restored (the particle source of the scenario is not read again).
    pub fn resume(loaded: &LoadedScenario, state: &State) -> Result<Self> {
        let particles: Particles = state.decode("particles")?;
        check_restored_particles(&particles, loaded.scenario.species.len())?;
        let mut sim = Self::build(loaded, Some(particles))?;
        let dt = sim.clock().dt;
        sim.load_state(state)?;
        let restored = sim.clock();
        if restored.dt.to_bits() != dt.to_bits() {
            bail!(
                "the checkpoint's time step {:e} s is not its scenario's {dt:e} s: it was not written for this scenario",
                restored.dt
            );
        }
        let n = sim.particles().len();
        let list = sim.world.resource::<NeighbourList>();
        let built = !list.row_start.is_empty();
        let consistent = !built
            || (list.row_start.len() == n + 1
                && list.reference_position.len() == n
                && list
                    .row_start
                    .last()
                    .is_some_and(|&e| e as usize == list.partner.len())
                && list.partner.iter().all(|&j| (j as usize) < n));
        if !consistent {
            bail!(
                "the checkpoint's neighbour list does not fit its {n} particles: it is damaged or forged"
            );
        }
        Ok(sim)
    }

    fn build(loaded: &LoadedScenario, initial: Option<Particles>) -> Result<Self> {
        let s = &loaded.scenario;
        let mut world = World::new();
        let factor = s.stiffness_factor;
        let material = |name: &str| -> Material {
            let m = s
                .materials
                .iter()
                .find(|m| m.name == name)
                .expect("validated material");
            Material {
                name: m.name.clone(),
                youngs_modulus: m.youngs_modulus * factor,
                poisson_ratio: m.poisson_ratio,
                density: m.density,
                friction: m.friction,
                work_function: m.work_function,
            }
        };
        let species = SpeciesTable {
            species: s
                .species
                .iter()
                .map(|sp| Species {
                    name: sp.name.clone(),
                    material: material(&sp.material),
                    radius: sp.radius,
                })
                .collect(),
        };
        let dimension = match s.dimension {
            DimensionSpec::Quasi2d => Dimension::Quasi2d {
                depth: s.column.depth,
            },
            DimensionSpec::ThreeD => Dimension::ThreeD,
        };
        let column = Column {
            width: s.column.width,
            height: s.column.height,
            depth: s.column.depth,
            dimension,
        };
        let walls = Walls {
            walls: s
                .walls
                .iter()
                .map(|w| wall(w.side, &column, material(&w.material), w.conductive))
                .collect(),
        };
        let resumed = initial.is_some();
        // The file and line of each particle read from a file, for the messages below.
        let mut rows: Option<(PathBuf, Vec<usize>)> = None;
        let particles = match (initial, &s.particles) {
            (Some(p), _) => p,
            (None, ParticleSource::Insert { count, region }) => {
                insert_random(s, &species, *count, region, s.seed)?
            }
            (
                None,
                ParticleSource::Csv {
                    path,
                    species: default,
                },
            ) => {
                let path = loaded.resolve(path);
                let (p, lines) =
                    crate::output::read_particles_csv_lines(&path, &species, default.as_deref())
                        .with_context(|| format!("reading particles from {}", path.display()))?;
                rows = Some((path, lines));
                p
            }
        };
        let place = |of: &[usize]| -> String {
            let names: Vec<String> = of
                .iter()
                .map(|&i| match &rows {
                    Some((path, lines)) => format!("{}:{}", path.display(), lines[i]),
                    None if resumed => "the checkpoint".to_string(),
                    None => "the inserted particles".to_string(),
                })
                .collect();
            if names.len() == 2 && names[0] == names[1] {
                names[0].clone()
            } else {
                names.join(" and ")
            }
        };
        if dimension.is_quasi2d()
            && let Some(i) = particles.position.iter().position(|x| x.z != 0.0)
        {
            bail!(
                "{}: quasi-2D scenario: every particle centre must have z = 0",
                place(&[i])
            );
        }
        if resumed {
            // A resumed state may have lost particles through an open top: overlaps only.
            crate::health::check_overlaps(&particles, &walls, s.checks.max_overlap, &place)?;
        } else {
            crate::health::check_initial_particles(
                &particles,
                &column,
                &walls,
                s.checks.max_overlap,
                &place,
            )?;
        }
        let dt = crate::scenario::time_step(s, &species);
        world.insert_resource(particles);
        world.insert_resource(species);
        world.insert_resource(walls);
        world.insert_resource(column);
        world.insert_resource(Clock { dt, step: 0 });
        world.insert_resource(Gravity::default());
        world.insert_resource(StiffnessFactor(factor));
        world.insert_resource(ContactEvents::default());
        world.insert_resource(ContactStats::default());
        world.insert_resource(HeldForces::default());
        world.insert_resource(NeighbourList::default());
        track::<HeldForces>(&mut world);
        NeighbourList::track(&mut world);
        world.insert_resource(Observables::default());
        world.insert_resource(MirrorSync::default());
        world.insert_resource(SnapshotWriters::default());
        world.insert_resource(TimeSeries::default());
        let mut persisted = Persisted::default();
        persisted.add::<Particles>("particles");
        persisted.add::<Clock>("clock");
        persisted.add::<NeighbourList>("neighbour_list");
        persisted.add::<ContactStats>("contact_stats");
        persisted.add::<TimeSeries>("timeseries");
        world.insert_resource(persisted);
        crate::plugins::core::add_core_observables(&mut world);
        spawn_entities(&mut world);

        let mut schedule = Schedule::new(DemStep);
        schedule.set_executor(SingleThreadedExecutor::new());
        for w in StepSet::ORDER.windows(2) {
            schedule.configure_sets(w[1].after(w[0]));
        }
        for (rank, &k) in entry_order(s).iter().enumerate() {
            let entry = &s.systems[k];
            schedule.configure_sets(Slot(rank).in_set(entry.params.step()));
            if rank > 0 {
                schedule.configure_sets(Slot(rank).after(Slot(rank - 1)));
            }
            let mut ctx = Install {
                world: &mut world,
                schedule: &mut schedule,
                slot: Slot(rank),
                every: entry.every,
            };
            entry
                .params
                .install(&mut ctx)
                .with_context(|| format!("installing system `{}`", entry.name))?;
        }
        let header = std::iter::once("time".to_string())
            .chain(
                world
                    .resource::<Observables>()
                    .0
                    .iter()
                    .map(|o| o.column.clone()),
            )
            .collect();
        world.resource_mut::<TimeSeries>().header = header;
        schedule
            .initialize(&mut world)
            .context("building the step schedule")?;
        Ok(Simulation {
            world,
            schedule,
            scenario: s.clone(),
        })
    }

    /// Starts timing the scenario entries: from now on every step adds the wall time of each
    /// entry's slot to the [`StepProfile`] resource (one clock reading per slot).
    pub fn profile_steps(&mut self) {
        let order = entry_order(&self.scenario);
        let n = order.len();
        self.world.insert_resource(StepProfile {
            names: order
                .iter()
                .map(|&k| self.scenario.systems[k].name.clone())
                .collect(),
            seconds: vec![0.0; n + 1],
            last: Instant::now(),
        });
        for k in 0..=n {
            // Stamp k closes slot k - 1; stamp 0 closes the time between steps (bucket n).
            let bucket = if k == 0 { n } else { k - 1 };
            let mut stamp = (move |mut p: ResMut<StepProfile>| p.stamp(bucket)).into_configs();
            if k > 0 {
                stamp = stamp.after(Slot(k - 1));
            }
            if k < n {
                stamp = stamp.before(Slot(k));
            }
            self.schedule.add_systems(stamp);
        }
    }

    /// One DEM step.
    pub fn step(&mut self) {
        self.schedule.run(&mut self.world);
        self.world.resource_mut::<Clock>().step += 1;
    }

    pub fn clock(&self) -> Clock {
        *self.world.resource::<Clock>()
    }

    pub fn particles(&self) -> &Particles {
        self.world.resource::<Particles>()
    }

    pub fn timeseries(&self) -> &TimeSeries {
        self.world.resource::<TimeSeries>()
    }

    /// The last sampled value of a timeseries column.
    pub fn last(&self, column: &str) -> Option<f64> {
        let ts = self.timeseries();
        let k = ts.header.iter().position(|c| c == column)?;
        ts.rows.last().map(|r| r[k])
    }

    /// Serialises every persisted resource, by name.
    pub fn save_state(&self) -> Result<State> {
        let p = self.world.resource::<Persisted>();
        let resources =
            p.0.iter()
                .map(|(name, (save, _, _))| {
                    Ok((
                        name.to_string(),
                        save(&self.world).with_context(|| format!("saving {name}"))?,
                    ))
                })
                .collect::<Result<_>>()?;
        Ok(State {
            encoding: Encoding::Postcard,
            resources,
        })
    }

    /// Restores the persisted resources saved by [`Simulation::save_state`].
    pub fn load_state(&mut self, state: &State) -> Result<()> {
        let entries: Vec<(&'static str, LoadFn, Presence)> = self
            .world
            .resource::<Persisted>()
            .0
            .iter()
            .map(|(n, (_, l, presence))| (*n, *l, *presence))
            .collect();
        for (name, load, presence) in entries {
            let Some(bytes) = state.resources.get(name) else {
                if presence == Presence::Optional {
                    continue;
                }
                bail!("checkpoint has no `{name}`");
            };
            load(&mut self.world, bytes, state.encoding)
                .with_context(|| format!("restoring {name}"))?;
        }
        Ok(())
    }
}

/// Refuses restored particles whose arrays differ in length or that refer to a species the
/// scenario does not have (a checkpoint that is not of its scenario).
fn check_restored_particles(p: &Particles, species: usize) -> Result<()> {
    let n = p.id.len();
    let lengths = [
        p.species.len(),
        p.radius.len(),
        p.mass.len(),
        p.inv_mass.len(),
        p.inv_inertia.len(),
        p.position.len(),
        p.velocity.len(),
        p.angular_velocity.len(),
        p.force.len(),
        p.torque.len(),
        p.charge.len(),
        p.work_function.len(),
    ];
    if lengths.iter().any(|&l| l != n) {
        bail!("the checkpoint's particle arrays differ in length: it is damaged or forged");
    }
    if let Some(i) = p.species.iter().position(|&k| k as usize >= species) {
        bail!(
            "particle {} of the checkpoint is of species {}, but its scenario has {species} species",
            p.id[i],
            p.species[i]
        );
    }
    if let Some(i) = (0..n).find(|&i| !(p.radius[i] > 0.0 && p.mass[i] > 0.0)) {
        bail!(
            "particle {} of the checkpoint has radius {:e} m and mass {:e} kg: it is damaged or forged",
            p.id[i],
            p.radius[i],
            p.mass[i]
        );
    }
    Ok(())
}

/// The plane of a column side, normal into the domain.
fn wall(side: Side, c: &Column, material: Material, conductive: bool) -> Wall {
    let (normal, offset) = match side {
        Side::Left => (DVec3::X, 0.0),
        Side::Right => (-DVec3::X, -c.width),
        Side::Bottom => (DVec3::Y, 0.0),
        Side::Top => (-DVec3::Y, -c.height),
        Side::Front => (DVec3::Z, 0.0),
        Side::Back => (-DVec3::Z, -c.depth),
    };
    Wall {
        name: format!("{side:?}").to_lowercase(),
        normal,
        offset,
        material,
        conductive,
    }
}

/// Random sequential placement of `count` non-overlapping spheres in `region` (seeded). Species
/// counts are the rounded shares (the last species takes the remainder), placed in random order.
fn insert_random(
    s: &Scenario,
    table: &SpeciesTable,
    count: usize,
    region: &crate::scenario::Region,
    seed: u64,
) -> Result<Particles> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let r_max = table.species.iter().map(|sp| sp.radius).fold(0.0, f64::max);
    let planar = s.dimension == DimensionSpec::Quasi2d;
    let (lo, hi) = (DVec3::from(region.min), DVec3::from(region.max));
    let room = hi - lo - DVec3::splat(2.0 * r_max);
    if room.x <= 0.0 || room.y <= 0.0 || (!planar && room.z <= 0.0) {
        bail!("the insertion region is smaller than a particle");
    }
    let mut kinds: Vec<u16> = Vec::with_capacity(count);
    for (k, sp) in s.species.iter().enumerate() {
        let n = if k + 1 == s.species.len() {
            count - kinds.len()
        } else {
            (sp.share * count as f64).round() as usize
        };
        kinds.extend(std::iter::repeat_n(k as u16, n.min(count - kinds.len())));
    }
    for k in (1..kinds.len()).rev() {
        kinds.swap(k, rng.random_range(0..=k));
    }
    let mut p = Particles::default();
    let mut grid: std::collections::HashMap<(i64, i64, i64), Vec<usize>> = Default::default();
    let cell = 2.0 * r_max;
    let key = |x: DVec3| {
        (
            (x.x / cell).floor() as i64,
            (x.y / cell).floor() as i64,
            (x.z / cell).floor() as i64,
        )
    };
    for (n, &kind) in kinds.iter().enumerate() {
        let sp = &table.species[kind as usize];
        let r = sp.radius;
        let mut placed = false;
        for _attempt in 0..100_000 {
            let mut x = DVec3::new(
                rng.random_range(lo.x + r..hi.x - r),
                rng.random_range(lo.y + r..hi.y - r),
                0.0,
            );
            if !planar {
                x.z = rng.random_range(lo.z + r..hi.z - r);
            }
            let (a, b, c) = key(x);
            let overlaps = (a - 1..=a + 1).any(|i| {
                (b - 1..=b + 1).any(|j| {
                    (c - 1..=c + 1).any(|k| {
                        grid.get(&(i, j, k)).is_some_and(|v| {
                            v.iter()
                                .any(|&m| (p.position[m] - x).length() < p.radius[m] + r)
                        })
                    })
                })
            });
            if !overlaps {
                grid.entry((a, b, c)).or_default().push(n);
                p.push(n as u64 + 1, kind, sp, r, x);
                placed = true;
                break;
            }
        }
        if !placed {
            bail!(
                "could not place particle {} of {count} without overlap in the insertion region: enlarge the region",
                n + 1
            );
        }
    }
    Ok(p)
}
