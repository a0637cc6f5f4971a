//! # triboflow-systems
//!
//! Components, resources and physics systems of triboflow. Pure computation: no files, no CLI.
//!
//! The hot state of a run lives in dense, index-ordered arrays held as ECS resources
//! ([`state::Particles`], [`neighbour::NeighbourList`], ...). Every physical effect is a bevy
//! system over those arrays, placed in one of the ordered [`StepSet`]s below; the ECS entities
//! (particles, walls, gas cells, see [`components`]) mirror the arrays and are synchronised at the
//! diagnostics rate (per-step gather/scatter through queries would cost more than the whole
//! contact step).
//!
//! One DEM step runs the sets in this order:
//!
//! 1. [`StepSet::NeighbourGrid`]  - cell grid and Verlet list with a skin
//! 2. [`StepSet::ContactForces`]  - Hertz + Mindlin-Deresiewicz contacts (particles and walls)
//! 3. [`StepSet::ChargeTransfer`] - contact electrification
//! 4. [`StepSet::Electrostatics`] - Coulomb and image forces
//! 5. [`StepSet::DragCoupling`]   - gas-particle forces and momentum sources
//! 6. [`StepSet::GasUpdate`]      - the volume-averaged gas
//! 7. [`StepSet::BodyForces`]     - user force systems, external fields
//! 8. [`StepSet::Integration`]    - leapfrog (velocity Verlet) update, constraint, force reset;
//!    the integrator gets every force of the step through one contract, [`forces::StepForces`]
//! 9. [`StepSet::Diagnostics`]    - observables, component synchronisation

use bevy_ecs::schedule::SystemSet;
use serde::{Deserialize, Serialize};

pub mod charging;
pub mod components;
pub mod contact;
pub mod coulomb_column;
pub mod diagnostics;
pub mod electrostatics;
pub mod forces;
pub mod gas;
pub mod integrate;
pub mod neighbour;
pub mod parallel;
pub mod renumber;
pub mod state;

pub use glam::DVec3;

/// The ordered phases of one DEM step (see the crate docs).
#[derive(
    SystemSet, Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize,
)]
pub enum StepSet {
    NeighbourGrid,
    ContactForces,
    ChargeTransfer,
    Electrostatics,
    DragCoupling,
    GasUpdate,
    BodyForces,
    Integration,
    Diagnostics,
}

impl StepSet {
    /// All sets in step order.
    pub const ORDER: [StepSet; 9] = [
        StepSet::NeighbourGrid,
        StepSet::ContactForces,
        StepSet::ChargeTransfer,
        StepSet::Electrostatics,
        StepSet::DragCoupling,
        StepSet::GasUpdate,
        StepSet::BodyForces,
        StepSet::Integration,
        StepSet::Diagnostics,
    ];

    /// Human-readable name of the phase.
    pub fn label(self) -> &'static str {
        match self {
            StepSet::NeighbourGrid => "neighbour grid",
            StepSet::ContactForces => "contact forces",
            StepSet::ChargeTransfer => "charge transfer",
            StepSet::Electrostatics => "Coulomb and image forces",
            StepSet::DragCoupling => "drag coupling",
            StepSet::GasUpdate => "gas update",
            StepSet::BodyForces => "body forces",
            StepSet::Integration => "integration",
            StepSet::Diagnostics => "diagnostics",
        }
    }
}

/// Vacuum permittivity eps0 [F/m].
pub const EPSILON_0: f64 = 8.854_187_812_8e-12;
