//! `hertz_mindlin`: soft-sphere contacts between particles and with walls (docs/physics.md section 2).
//!
//! With overlap delta, contact radius a = sqrt(R* delta), 1/E* = (1-nu_i^2)/E_i + (1-nu_j^2)/E_j,
//! 1/G* = (2-nu_i)/G_i + (2-nu_j)/G_j, 1/R* = 1/R_i + 1/R_j (wall: R* = R_i), m* the reduced mass:
//!
//! - normal (Hertz): F_n = (4/3) E* a delta, optionally damped (Tsuji) by -eta_n v_n with
//!   eta_n = alpha(e) sqrt(m* k_n), k_n = (4/3) E* a, alpha solved exactly from e (see
//!   [`tsuji_alpha`]); as in Tsuji's model (and LAMMPS) the damped F_n is not clipped;
//! - tangential (Mindlin-Deresiewicz, no-slip simplified): incremental spring
//!   dF_t = k_t v_t dt with k_t = 8 G* a, kept in the pair history, projected onto the current
//!   tangent plane every step, plus damping eta_t = ratio * eta_n, capped by |F_t| <= mu F_n
//!   (mu the geometric mean of the two frictions, F_n clipped at 0 for the cap);
//! - contact area S = pi a^2 = pi R* delta, whose maximum per collision is kept for charging.
//!
//! Files: `law.rs` the force law of one pair and its constants, `pass.rs` the pass over the
//! neighbour list (pass 1 per chunk of rows, pass 2 the cross-chunk reactions), `walls.rs` the
//! history of the particle-wall contacts.

mod law;
mod pass;
mod walls;

pub use law::*;
pub use pass::PairConstants;
pub(crate) use pass::add_pending_reactions;
use pass::contact_forces;
pub use walls::WallContactHistory;

use crate::Params;
use crate::neighbour::NeighbourList;
use crate::state::*;
use bevy_ecs::prelude::*;
use glam::{DVec2, DVec3};
use serde::{Deserialize, Serialize};

/// Parameters of the `hertz_mindlin` system.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, Params)]
#[serde(default, deny_unknown_fields)]
pub struct HertzMindlinParams {
    /// Coefficient of restitution e for Tsuji damping; `None`: elastic (the paper's spheres).
    /// At least 0.01: below it the Tsuji contact is nearly critically damped, lasts ever longer
    /// and its rebound fades to nothing (see `tsuji_alpha`).
    #[param(unit = "-", default = None, min = 0.01, max = 1.0)]
    pub restitution: Option<f64>,
    /// Tangential damping eta_t / eta_n (used only with a restitution).
    #[param(unit = "-", default = 1.0, min = 0.0)]
    pub tangential_damping_ratio: f64,
}

/// System: particle-particle and particle-wall contact forces, added to the particle forces and
/// torques, with contact counters and (when asked for) contact events. A quasi-2D bed runs the
/// plane kernel, a 3D bed the space kernel. The forces of the pairs that cross a chunk boundary
/// reach their second particle through the force contract ([`crate::forces`]): in the
/// integrator's loop, or at once for the component mirror.
#[allow(clippy::too_many_arguments)]
pub fn hertz_mindlin(
    model: Res<ContactModel>,
    clock: Res<Clock>,
    column: Res<Column>,
    walls: Res<Walls>,
    mut list: ResMut<NeighbourList>,
    mut wall_history: ResMut<WallContactHistory>,
    mut particles: ResMut<Particles>,
    mut events: ResMut<ContactEvents>,
    mut stats: ResMut<ContactStats>,
    mut constants: ResMut<PairConstants>,
) {
    let args = (
        &*model,
        clock.dt,
        &*walls,
        &mut *list,
        &mut *wall_history,
        &mut *particles,
        &mut *events,
        &mut *stats,
        &mut *constants,
    );
    match column.dimension {
        Dimension::Quasi2d { .. } => contact_forces::<DVec2>(args),
        Dimension::ThreeD => contact_forces::<DVec3>(args),
    }
}
