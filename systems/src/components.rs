//! ECS components of particles, walls and gas cells. Plain data with serde.
//!
//! The entities mirror the dense arrays of [`crate::state`] (particle entity k carries
//! `ParticleIndex(k)`): [`sync_particle_components`] writes the arrays into the components at the
//! diagnostics rate and before outputs; systems written over components (see the plug-in example)
//! run between [`sync_particle_components`] and [`apply_component_forces`], which copies their
//! force and torque back into the arrays.

use crate::forces::StepForces;
use crate::neighbour::NeighbourList;
use crate::state::{Column, Particles, Walls};
use bevy_ecs::prelude::*;
use glam::DVec3;
use serde::{Deserialize, Serialize};

/// Index of a particle entity in the dense arrays.
#[derive(Component, Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ParticleIndex(pub u32);

/// Centre position \[m\].
#[derive(Component, Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Position(pub DVec3);

/// Velocity [m/s].
#[derive(Component, Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Velocity(pub DVec3);

/// Angular velocity [rad/s].
#[derive(Component, Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct AngularVelocity(pub DVec3);

/// Force accumulated in the current step \[N\].
#[derive(Component, Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Force(pub DVec3);

/// Torque accumulated in the current step [N m].
#[derive(Component, Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Torque(pub DVec3);

/// Radius \[m\] and mass \[kg\].
#[derive(Component, Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Body {
    pub radius: f64,
    pub mass: f64,
}

/// Charge \[C\].
#[derive(Component, Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Charge(pub f64);

/// Work function \[V\].
#[derive(Component, Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct WorkFunction(pub f64);

/// Index into the species table.
#[derive(Component, Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct SpeciesId(pub u16);

/// One ongoing particle-particle contact seen from the particle that holds it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ContactRecord {
    /// Id of the other particle.
    pub partner_id: u64,
    /// Tangential (Mindlin) spring force on this particle \[N\].
    pub tangential_force: DVec3,
    /// Largest contact area of this collision so far [m^2].
    pub max_area: f64,
}

/// Ongoing contacts of a particle (those it holds in the half neighbour list).
#[derive(Component, Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ContactHistory(pub Vec<ContactRecord>);

/// A wall entity: index into [`Walls`].
#[derive(Component, Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct WallIndex(pub u16);

/// Wall plane n . x = offset (n into the domain) and whether it is a grounded conductor.
#[derive(Component, Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct WallPlane {
    pub normal: DVec3,
    pub offset: f64,
    pub conductive: bool,
}

/// Spawns one entity per particle and per wall, mirroring the arrays (the particle entities
/// follow renumberings: [`renumber_entities`]).
pub fn spawn_entities(world: &mut World) {
    crate::renumber::track_with::<ParticleIndex>(world, renumber_entities);
    let n = world.resource::<Particles>().len();
    let walls = world.resource::<Walls>().walls.clone();
    world.spawn_batch((0..n as u32).map(|i| {
        (
            ParticleIndex(i),
            (
                Position::default(),
                Velocity::default(),
                AngularVelocity::default(),
            ),
            (Force::default(), Torque::default(), Body::default()),
            (
                Charge::default(),
                WorkFunction::default(),
                SpeciesId::default(),
            ),
            ContactHistory::default(),
        )
    }));
    for (k, w) in walls.iter().enumerate() {
        world.spawn((
            WallIndex(k as u16),
            WallPlane {
                normal: w.normal,
                offset: w.offset,
                conductive: w.conductive,
            },
            WorkFunction(w.material.work_function),
        ));
    }
    sync_particle_components(world);
    sync_contact_history(world);
}

type ParticleComponents<'a> = (
    &'a ParticleIndex,
    (&'a mut Position, &'a mut Velocity, &'a mut AngularVelocity),
    (&'a mut Force, &'a mut Torque, &'a mut Body),
    (&'a mut Charge, &'a mut WorkFunction, &'a mut SpeciesId),
);

/// Writes the dense particle arrays into the particle components, with the step's contact
/// forces completed first if the contact pass left some pending (so that a component system
/// sees every force added so far).
pub fn sync_particle_components(world: &mut World) {
    let planar = world
        .get_resource::<Column>()
        .is_some_and(|c| c.dimension.is_quasi2d());
    if world
        .get_resource::<NeighbourList>()
        .is_some_and(|l| l.cross_chunk_pending)
    {
        world.resource_scope(|world, mut list: Mut<NeighbourList>| {
            let p = &mut *world.resource_mut::<Particles>();
            StepForces::take_contacts(Some(&mut list), &p.radius, planar)
                .apply_all(&mut p.force, &mut p.torque)
        });
    }
    world.resource_scope(|world, p: Mut<Particles>| {
        let mut query = world.query::<ParticleComponents>();
        for (idx, (mut x, mut v, mut w), (mut f, mut t, mut b), (mut q, mut phi, mut s)) in
            query.iter_mut(world)
        {
            let i = idx.0 as usize;
            x.0 = p.position[i];
            v.0 = p.velocity[i];
            w.0 = p.angular_velocity[i];
            f.0 = p.force[i];
            t.0 = p.torque[i];
            *b = Body {
                radius: p.radius[i],
                mass: p.mass[i],
            };
            q.0 = p.charge[i];
            phi.0 = p.work_function[i];
            s.0 = p.species[i];
        }
    });
}

/// The ongoing contacts of `list` held by each particle (the pairs it is the first member of).
fn contact_records(list: &NeighbourList, p: &Particles) -> Vec<Vec<ContactRecord>> {
    (0..p.len())
        .map(|i| {
            if list.row_start.len() != p.len() + 1 {
                return Vec::new();
            }
            (list.row_start[i] as usize..list.row_start[i + 1] as usize)
                .filter(|&k| list.history[k].max_area > 0.0)
                .map(|k| ContactRecord {
                    partner_id: p.id[list.partner[k] as usize],
                    tangential_force: list.history[k].tangential_force,
                    max_area: list.history[k].max_area,
                })
                .collect()
        })
        .collect()
}

/// Writes the ongoing contacts of the neighbour list into the `ContactHistory` components.
pub fn sync_contact_history(world: &mut World) {
    let Some(records) = world
        .get_resource::<NeighbourList>()
        .map(|l| contact_records(l, world.resource::<Particles>()))
    else {
        return;
    };
    let mut query = world.query::<(&ParticleIndex, &mut ContactHistory)>();
    for (idx, mut hist) in query.iter_mut(world) {
        hist.0.clone_from(&records[idx.0 as usize]);
    }
}

/// Copies the force and torque components back into the arrays (after component systems ran).
pub fn apply_component_forces(
    mut p: ResMut<Particles>,
    query: Query<(&ParticleIndex, &Force, &Torque)>,
) {
    for (idx, f, t) in &query {
        let i = idx.0 as usize;
        p.force[i] = f.0;
        p.torque[i] = t.0;
    }
}

/// Renumbering hook of the entity mirror: each particle entity points at its new index.
pub fn renumber_entities(world: &mut World, perm: &crate::renumber::Permutation) {
    for mut index in world.query::<&mut ParticleIndex>().iter_mut(world) {
        index.0 = perm.old_to_new[index.0 as usize];
    }
}
