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

use crate::neighbour::{NeighbourList, PairForce, PairHistory, row_pairs};
use crate::parallel::{chunk_ranges, split_at_bounds, thread_share};
use crate::state::*;
use bevy_ecs::prelude::*;
use glam::{DVec2, DVec3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::ops::{Add, AddAssign, Mul, MulAssign, Neg, Range, Sub};

/// Parameters of the `hertz_mindlin` system.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HertzMindlinParams {
    /// Coefficient of restitution e for Tsuji damping; `None` = elastic (the paper's spheres).
    pub restitution: Option<f64>,
    /// Tangential damping eta_t / eta_n (used only with a restitution).
    pub tangential_damping_ratio: f64,
}

impl Default for HertzMindlinParams {
    fn default() -> Self {
        HertzMindlinParams {
            restitution: None,
            tangential_damping_ratio: 1.0,
        }
    }
}

/// Restitution of a Hertz contact with Tsuji damping of prefactor `alpha`. With
/// eta_n = alpha sqrt(m* k_n) the impact reduces to x'' = -x^(3/2) - alpha x^(1/4) x' (x the
/// overlap in units of any reference overlap), so e depends on alpha only; this integrates that
/// equation (RK4 with step 2e-3 of a contact lasting ~3.2: error ~1e-10, the same unclipped force
/// law as the contact kernel) from x = 0, x' = 1 to separation and returns -x'(end).
pub fn tsuji_restitution(alpha: f64) -> f64 {
    let accel = |x: f64, v: f64| {
        let x = x.max(0.0);
        -x * x.sqrt() - alpha * x.sqrt().sqrt() * v
    };
    let (mut x, mut v, h) = (0.0f64, 1.0f64, 2e-3);
    loop {
        let (k1x, k1v) = (v, accel(x, v));
        let (k2x, k2v) = (
            v + 0.5 * h * k1v,
            accel(x + 0.5 * h * k1x, v + 0.5 * h * k1v),
        );
        let (k3x, k3v) = (
            v + 0.5 * h * k2v,
            accel(x + 0.5 * h * k2x, v + 0.5 * h * k2v),
        );
        let (k4x, k4v) = (v + h * k3v, accel(x + h * k3x, v + h * k3v));
        let x_new = x + h / 6.0 * (k1x + 2.0 * k2x + 2.0 * k3x + k4x);
        let v_new = v + h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v);
        if x_new <= 0.0 && v_new < 0.0 {
            // Separation inside this step: interpolate the velocity at x = 0.
            let s = x / (x - x_new);
            return -(v + s * (v_new - v));
        }
        (x, v) = (x_new, v_new);
    }
}

/// Tsuji damping prefactor alpha for a coefficient of restitution e in (0, 1]: the inverse of
/// [`tsuji_restitution`] by bisection (alpha(1) = 0).
pub fn tsuji_alpha(e: f64) -> f64 {
    if e >= 1.0 {
        return 0.0;
    }
    let (mut lo, mut hi) = (0.0, 1.0);
    while tsuji_restitution(hi) > e {
        hi *= 2.0;
    }
    for _ in 0..48 {
        let mid = 0.5 * (lo + hi);
        if tsuji_restitution(mid) > e {
            lo = mid
        } else {
            hi = mid
        }
    }
    0.5 * (lo + hi)
}

/// Material coefficients of one kind of contact.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ContactCoefficients {
    /// Effective Young's modulus E* \[Pa\].
    pub e_star: f64,
    /// Effective shear modulus G* \[Pa\].
    pub g_star: f64,
    /// Friction coefficient mu [-].
    pub friction: f64,
    /// Tsuji prefactor alpha [-] (0: elastic).
    pub damping_alpha: f64,
}

impl ContactCoefficients {
    pub fn between(a: &Material, b: &Material, restitution: Option<f64>) -> Self {
        let e = |m: &Material| (1.0 - m.poisson_ratio * m.poisson_ratio) / m.youngs_modulus;
        let g = |m: &Material| (2.0 - m.poisson_ratio) / m.shear_modulus();
        ContactCoefficients {
            e_star: 1.0 / (e(a) + e(b)),
            g_star: 1.0 / (g(a) + g(b)),
            friction: (a.friction * b.friction).sqrt(),
            damping_alpha: restitution.map_or(0.0, tsuji_alpha),
        }
    }
}

/// The constants of the force law of one contact, from its coefficients, reduced radius R* and
/// reduced mass m*. With s = sqrt(delta): k_n = `normal` s, eta_n = `damping` sqrt(s),
/// k_t = `tangential` s, S = `area` delta (the module's equations, with a = sqrt(R*) s).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ContactConstants {
    /// (4/3) E* sqrt(R*) \[N m^-3/2\].
    pub normal: f64,
    /// alpha sqrt(m* (4/3) E* sqrt(R*)) \[kg s^-1 m^-1/4\] (0: elastic).
    pub damping: f64,
    /// 8 G* sqrt(R*) \[N m^-3/2\].
    pub tangential: f64,
    /// Friction coefficient mu [-].
    pub friction: f64,
    /// pi R* \[m\].
    pub area: f64,
}

impl ContactConstants {
    pub fn new(c: &ContactCoefficients, r_star: f64, m_star: f64) -> Self {
        let sqrt_r = r_star.sqrt();
        let normal = 4.0 / 3.0 * c.e_star * sqrt_r;
        ContactConstants {
            normal,
            damping: c.damping_alpha * (m_star * normal).sqrt(),
            tangential: 8.0 * c.g_star * sqrt_r,
            friction: c.friction,
            area: std::f64::consts::PI * r_star,
        }
    }
}

/// The contact model of a run: coefficients per species pair and per species-wall pair.
#[derive(Resource, Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ContactModel {
    pub species_count: usize,
    pub wall_count: usize,
    /// Indexed `s_i * species_count + s_j`.
    pub pair: Vec<ContactCoefficients>,
    /// Indexed `s_i * wall_count + wall`.
    pub wall: Vec<ContactCoefficients>,
    pub tangential_damping_ratio: f64,
}

impl ContactModel {
    pub fn new(params: &HertzMindlinParams, species: &SpeciesTable, walls: &Walls) -> Self {
        let s = &species.species;
        let pair = s
            .iter()
            .flat_map(|a| {
                s.iter().map(|b| {
                    ContactCoefficients::between(&a.material, &b.material, params.restitution)
                })
            })
            .collect();
        let wall = s
            .iter()
            .flat_map(|a| {
                walls.walls.iter().map(|w| {
                    ContactCoefficients::between(&a.material, &w.material, params.restitution)
                })
            })
            .collect();
        ContactModel {
            species_count: s.len(),
            wall_count: walls.walls.len(),
            pair,
            wall,
            tangential_damping_ratio: params.tangential_damping_ratio,
        }
    }
}

/// The force-law constants and the two members of every listed pair, in list order: derived
/// state, recomputed at each neighbour-list build (R* and m* of the pair, coefficients of its
/// species pair). The members are a checked copy of the list's: at every update, each pair
/// (i, j) is checked to have i < j < `particles` (the first members ascend by construction: the
/// rows are walked in order), which is what lets the contact kernel index the particle arrays
/// without bounds checks (see `contact_rows`).
#[derive(Resource, Clone, Debug, Default)]
pub struct PairConstants {
    constants: Vec<ContactConstants>,
    /// The first member i of each listed pair.
    first: Vec<u32>,
    /// The second member j of each listed pair.
    second: Vec<u32>,
    /// The particle count the members were checked against.
    particles: usize,
    /// The list build they belong to (`NeighbourList::builds`; 0: none yet).
    build: u64,
}

impl PairConstants {
    fn update(&mut self, model: &ContactModel, list: &NeighbourList, p: &Particles) {
        let ns = model.species_count;
        let n = p.len();
        self.constants.clear();
        self.first.clear();
        self.second.clear();
        for (i, k) in row_pairs(&list.row_start) {
            let j = list.partner[k] as usize;
            assert!(
                i < j && j < n,
                "neighbour list pair ({i}, {j}) out of order for {n} particles"
            );
            let (ri, rj, mi, mj) = (p.radius[i], p.radius[j], p.mass[i], p.mass[j]);
            self.constants.push(ContactConstants::new(
                &model.pair[p.species[i] as usize * ns + p.species[j] as usize],
                ri * rj / (ri + rj),
                mi * mj / (mi + mj),
            ));
            self.first.push(i as u32);
            self.second.push(j as u32);
        }
        self.particles = n;
        self.build = list.builds;
    }
}

/// History of the particle-wall contacts, indexed `i * wall_count + wall`, with the
/// particle-wall pairs that can touch before the next neighbour-list build.
#[derive(Resource, Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct WallContactHistory {
    pub history: Vec<PairHistory>,
    /// The pairs (i, wall), ascending, with a wall distance below R_i + skin/2 at the last list
    /// build, or touching then: no particle moves more than skin/2 between builds, so no other
    /// pair can touch. Each with its force-law constants (R* = R_i, m* = m_i). Derived state,
    /// not persisted: rebuilt on the first step after a restart.
    #[serde(skip)]
    near: Vec<(u32, u16, ContactConstants)>,
    /// The list build `near` belongs to (`NeighbourList::builds`; 0: none yet).
    #[serde(skip)]
    near_build: u64,
}

impl WallContactHistory {
    /// No contacts, for `len` = particles x walls.
    pub fn new(len: usize) -> Self {
        WallContactHistory {
            history: vec![PairHistory::default(); len],
            ..Default::default()
        }
    }

    /// The (particle, wall) pairs touching, of the walls chosen by `which`, ascending.
    pub fn touching<'a>(
        &'a self,
        walls: &'a [Wall],
        which: impl Fn(&Wall) -> bool + 'a,
    ) -> impl Iterator<Item = (usize, usize)> + 'a {
        let nw = walls.len().max(1);
        self.history
            .iter()
            .enumerate()
            .filter(move |(k, h)| h.max_area > 0.0 && which(&walls[k % nw]))
            .map(move |(k, _)| (k / nw, k % nw))
    }

    /// Lists the pairs that can touch before the next list build (see `near`).
    fn update_near(
        &mut self,
        model: &ContactModel,
        list: &NeighbourList,
        p: &Particles,
        walls: &[Wall],
    ) {
        let nw = walls.len();
        self.near.clear();
        for (i, x) in list.reference_position.iter().enumerate() {
            for (w, wall) in walls.iter().enumerate() {
                let touching = self.history[i * nw + w].max_area > 0.0;
                if touching || wall.distance(*x) < p.radius[i] + 0.5 * list.skin {
                    let c = &model.wall[p.species[i] as usize * nw + w];
                    let k = ContactConstants::new(c, p.radius[i], p.mass[i]);
                    self.near.push((i as u32, w as u16, k));
                }
            }
        }
        self.near_build = list.builds;
    }
}

impl crate::renumber::Renumber for WallContactHistory {
    /// The histories move with their particles; the candidate pairs are listed anew.
    fn renumber(&mut self, perm: &crate::renumber::Permutation) {
        let walls = self.history.len() / perm.len().max(1);
        perm.gather_blocks(&mut self.history, walls);
        self.near.clear();
        self.near_build = 0;
    }
}

/// The vector algebra of a contact: in space (`DVec3`, spins are vectors) or in the plane of a
/// quasi-2D bed (`DVec2`, spins about z are scalars). One kernel serves both; on a planar bed the
/// plane version gives bit-identical forces (every z term it drops is an exact zero) with about
/// half the arithmetic.
pub trait ContactSpace:
    Copy
    + Send
    + Sync
    + Add<Output = Self>
    + Sub<Output = Self>
    + Neg<Output = Self>
    + Mul<f64, Output = Self>
    + MulAssign<f64>
    + AddAssign
{
    /// Angular velocity or moment: `DVec3` in space, the z component in the plane.
    type Spin: Copy + Add<Output = Self::Spin> + Mul<f64, Output = Self::Spin> + AddAssign;
    const ZERO: Self;
    const SPIN_ZERO: Self::Spin;
    fn dot(self, other: Self) -> f64;
    fn length_squared(self) -> f64;
    /// w x n.
    fn spin_cross(w: Self::Spin, n: Self) -> Self;
    /// n x f.
    fn moment(n: Self, f: Self) -> Self::Spin;
    /// The components of a stored 3D vector this space uses.
    fn from_space(v: DVec3) -> Self;
    fn to_space(self) -> DVec3;
    fn spin_from_space(w: DVec3) -> Self::Spin;
    fn spin_to_space(w: Self::Spin) -> DVec3;
    /// `target += self`, touching only the components this space uses.
    fn add_to_space(self, target: &mut DVec3);
    /// `target += w`, touching only the components this space uses.
    fn spin_add_to_space(w: Self::Spin, target: &mut DVec3);
}

impl ContactSpace for DVec3 {
    type Spin = DVec3;
    const ZERO: Self = DVec3::ZERO;
    const SPIN_ZERO: DVec3 = DVec3::ZERO;
    #[inline(always)]
    fn dot(self, other: Self) -> f64 {
        DVec3::dot(self, other)
    }
    #[inline(always)]
    fn length_squared(self) -> f64 {
        DVec3::length_squared(self)
    }
    #[inline(always)]
    fn spin_cross(w: DVec3, n: Self) -> Self {
        w.cross(n)
    }
    #[inline(always)]
    fn moment(n: Self, f: Self) -> DVec3 {
        n.cross(f)
    }
    #[inline(always)]
    fn from_space(v: DVec3) -> Self {
        v
    }
    #[inline(always)]
    fn to_space(self) -> DVec3 {
        self
    }
    #[inline(always)]
    fn spin_from_space(w: DVec3) -> DVec3 {
        w
    }
    #[inline(always)]
    fn spin_to_space(w: DVec3) -> DVec3 {
        w
    }
    #[inline(always)]
    fn add_to_space(self, target: &mut DVec3) {
        *target += self;
    }
    #[inline(always)]
    fn spin_add_to_space(w: DVec3, target: &mut DVec3) {
        *target += w;
    }
}

impl ContactSpace for DVec2 {
    type Spin = f64;
    const ZERO: Self = DVec2::ZERO;
    const SPIN_ZERO: f64 = 0.0;
    #[inline(always)]
    fn dot(self, other: Self) -> f64 {
        DVec2::dot(self, other)
    }
    #[inline(always)]
    fn length_squared(self) -> f64 {
        DVec2::length_squared(self)
    }
    /// (w z) x n = w (-n_y, n_x).
    #[inline(always)]
    fn spin_cross(w: f64, n: Self) -> Self {
        DVec2::new(-(w * n.y), w * n.x)
    }
    /// (n x f)_z = n_x f_y - n_y f_x.
    #[inline(always)]
    fn moment(n: Self, f: Self) -> f64 {
        n.x * f.y - n.y * f.x
    }
    #[inline(always)]
    fn from_space(v: DVec3) -> Self {
        v.truncate()
    }
    #[inline(always)]
    fn to_space(self) -> DVec3 {
        self.extend(0.0)
    }
    #[inline(always)]
    fn spin_from_space(w: DVec3) -> f64 {
        w.z
    }
    #[inline(always)]
    fn spin_to_space(w: f64) -> DVec3 {
        DVec3::new(0.0, 0.0, w)
    }
    #[inline(always)]
    fn add_to_space(self, target: &mut DVec3) {
        target.x += self.x;
        target.y += self.y;
    }
    #[inline(always)]
    fn spin_add_to_space(w: f64, target: &mut DVec3) {
        target.z += w;
    }
}

/// What one contact evaluation gives.
pub struct ContactResult<V: ContactSpace> {
    /// Force on body i \[N\].
    pub force: V,
    /// n x F \[N\] (torque on i is R_i n x F).
    pub arm: V::Spin,
    /// Contact area S = pi R* delta [m^2].
    pub area: f64,
}

/// An overlap delta \[m\] with the roots the force law needs: sqrt(delta) \[m^1/2\] and
/// delta^(1/4) = sqrt(sqrt(delta)) \[m^1/4\].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Overlap {
    pub delta: f64,
    pub sqrt: f64,
    pub fourth_root: f64,
}

impl Overlap {
    /// The overlap `delta` \[m\] with its roots.
    #[inline(always)]
    pub fn new(delta: f64) -> Self {
        let sqrt = delta.sqrt();
        Overlap {
            delta,
            sqrt,
            fourth_root: sqrt.sqrt(),
        }
    }
}

/// Hertz + Mindlin force on body i of a touching pair (delta > 0) with constants `k`, n the unit
/// vector from i to the contact, `v_c` the velocity of body j relative to body i at the contact
/// point [m/s]. Updates the tangential spring in `spring`.
#[inline(always)]
pub fn hertz_mindlin_force<V: ContactSpace>(
    k: &ContactConstants,
    tangential_damping_ratio: f64,
    overlap: Overlap,
    n: V,
    v_c: V,
    dt: f64,
    spring: &mut V,
) -> ContactResult<V> {
    let Overlap {
        delta,
        sqrt: s_delta,
        fourth_root,
    } = overlap;
    let k_n = k.normal * s_delta;
    let v_n = v_c.dot(n);
    let v_t = v_c - n * v_n;
    let eta_n = k.damping * fourth_root;
    let f_n = k_n * delta - eta_n * v_n;
    let k_t = k.tangential * s_delta;
    let mut s = *spring - n * spring.dot(n) + v_t * (k_t * dt);
    let mut f_t = s + v_t * (tangential_damping_ratio * eta_n);
    let cap = k.friction * f_n.max(0.0);
    let f_t2 = f_t.length_squared();
    if f_t2 > cap * cap {
        f_t *= cap / f_t2.sqrt();
        s = f_t;
    }
    *spring = s;
    ContactResult {
        force: f_t - n * f_n,
        arm: V::moment(n, f_t),
        area: k.area * delta,
    }
}

/// Counters and events of one chunk.
#[derive(Default)]
struct ChunkTally {
    touching: u64,
    begun: u64,
    wall_touching: u64,
    wall_begun: u64,
    ended: Vec<ContactEnd>,
    gains: Vec<AreaGain>,
}

impl ChunkTally {
    /// Books a touching contact: counts a collision when it begins, keeps the largest area.
    #[inline(always)]
    fn touch(
        &mut self,
        h: &mut PairHistory,
        area: f64,
        i: usize,
        partner: Partner,
        record_gains: bool,
    ) {
        let (touching, begun) = match partner {
            Partner::Particle(_) => (&mut self.touching, &mut self.begun),
            Partner::Wall(_) => (&mut self.wall_touching, &mut self.wall_begun),
        };
        *touching += 1;
        if h.max_area == 0.0 {
            *begun += 1;
        }
        if area > h.max_area {
            if record_gains {
                self.gains.push(AreaGain {
                    i: i as u32,
                    partner,
                    gain: area - h.max_area,
                });
            }
            h.max_area = area;
        }
    }

    /// Books a separated pair: the end of a collision if it was touching.
    #[inline(always)]
    fn separate(&mut self, h: &mut PairHistory, i: usize, partner: Partner, record_ends: bool) {
        if h.max_area > 0.0 {
            if record_ends {
                self.ended.push(ContactEnd {
                    i: i as u32,
                    partner,
                    max_area: h.max_area,
                });
            }
            *h = PairHistory::default();
        }
    }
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

type ContactArgs<'a> = (
    &'a ContactModel,
    f64,
    &'a Walls,
    &'a mut NeighbourList,
    &'a mut WallContactHistory,
    &'a mut Particles,
    &'a mut ContactEvents,
    &'a mut ContactStats,
    &'a mut PairConstants,
);

/// The particle arrays the contact kernel reads.
struct Bodies<'a> {
    position: &'a [DVec3],
    velocity: &'a [DVec3],
    angular_velocity: &'a [DVec3],
    radius: &'a [f64],
}

impl<'a> Bodies<'a> {
    /// The arrays of `p` the kernel reads, and the force and torque arrays it adds to.
    fn split(p: &'a mut Particles) -> (Self, &'a mut [DVec3], &'a mut [DVec3]) {
        let bodies = Bodies {
            position: &p.position,
            velocity: &p.velocity,
            angular_velocity: &p.angular_velocity,
            radius: &p.radius,
        };
        (bodies, &mut p.force, &mut p.torque)
    }

    /// The same arrays cut to the length of `position` (panics if one is shorter): an index below
    /// that length is in bounds in every one of them (what `contact_rows` relies on).
    #[inline(always)]
    fn same_length(&self) -> Bodies<'a> {
        let n = self.position.len();
        Bodies {
            position: self.position,
            velocity: &self.velocity[..n],
            angular_velocity: &self.angular_velocity[..n],
            radius: &self.radius[..n],
        }
    }
}

/// The read-only inputs of a chunk of rows.
struct RowInputs<'a> {
    model: &'a ContactModel,
    dt: f64,
    walls: &'a [Wall],
    p: Bodies<'a>,
    /// The members and force-law constants of the listed pairs, from [`PairConstants`] (checked:
    /// i < j < n; i ascending).
    first: &'a [u32],
    second: &'a [u32],
    constants: &'a [ContactConstants],
    record_ends: bool,
    record_gains: bool,
}

/// The outputs of a chunk of rows: its slices of the pair arrays (from the chunk's first pair),
/// of the particle arrays (from its first particle) and of the wall histories.
struct RowOutputs<'a> {
    base: usize,
    history: &'a mut [PairHistory],
    pair_force: &'a mut [PairForce],
    force: &'a mut [DVec3],
    torque: &'a mut [DVec3],
    wall_history: &'a mut [PairHistory],
    tally: ChunkTally,
}

/// Pairs per block of [`contact_rows`].
const BLOCK: usize = 64;

/// The geometry of a block of up to [`BLOCK`] listed pairs (i, j), index b: separation
/// d = x_j - x_i \[m\], |d|^2 \[m^2\], R_i + R_j \[m\], 1/|d| \[1/m\] and the overlap
/// delta = R_i + R_j - |d| \[m\] with its square and fourth roots (NaN for pairs apart, which
/// the force loop skips on |d|^2 >= (R_i + R_j)^2).
struct BlockGeometry<V> {
    d: [V; BLOCK],
    dist2: [f64; BLOCK],
    rsum: [f64; BLOCK],
    inv_dist: [f64; BLOCK],
    delta: [f64; BLOCK],
    sqrt_delta: [f64; BLOCK],
    fourth_root_delta: [f64; BLOCK],
}

/// One pair of a [`BlockGeometry`].
struct PairGeometry<V> {
    d: V,
    dist2: f64,
    rsum: f64,
    inv_dist: f64,
    overlap: Overlap,
}

impl<V: ContactSpace> Default for BlockGeometry<V> {
    fn default() -> Self {
        BlockGeometry {
            d: [V::ZERO; BLOCK],
            dist2: [0.0; BLOCK],
            rsum: [0.0; BLOCK],
            inv_dist: [0.0; BLOCK],
            delta: [0.0; BLOCK],
            sqrt_delta: [0.0; BLOCK],
            fourth_root_delta: [0.0; BLOCK],
        }
    }
}

impl<V: ContactSpace> BlockGeometry<V> {
    /// The geometry of the first `n` pairs of the last [`BlockGeometry::measure`], in order.
    #[inline(always)]
    fn pairs(&self, n: usize) -> impl Iterator<Item = PairGeometry<V>> + '_ {
        let lengths = self.d[..n]
            .iter()
            .zip(&self.dist2[..n])
            .zip(&self.rsum[..n]);
        let roots = (self.inv_dist[..n].iter().zip(&self.delta[..n])).zip(
            self.sqrt_delta[..n]
                .iter()
                .zip(&self.fourth_root_delta[..n]),
        );
        lengths.zip(roots).map(
            |(((&d, &dist2), &rsum), ((&inv_dist, &delta), (&sqrt, &fourth_root)))| PairGeometry {
                d,
                dist2,
                rsum,
                inv_dist,
                overlap: Overlap {
                    delta,
                    sqrt,
                    fourth_root,
                },
            },
        )
    }

    /// Measures the pairs `first[b]`, `second[b]` (indices checked as for [`contact_rows`]).
    /// The roots are a separate loop over the block: without the gather it runs four pairs per
    /// vector instruction, and the chain of three dependent square roots of one pair no longer
    /// holds up the force law of the next pairs. The force law itself stays one loop with the
    /// scatter: split into vectorised loops of its own, the packing of the pairs' vectors into
    /// lanes and back cost what the lanes saved (both measurements: docs/PERFORMANCE.md,
    /// "Contact block roots").
    #[inline(always)]
    fn measure(&mut self, p: &Bodies, first: &[u32], second: &[u32]) {
        let n = first.len();
        let pairs = first.iter().zip(second);
        let out = self.d.iter_mut().zip(&mut self.dist2).zip(&mut self.rsum);
        for ((&i, &j), ((d, dist2), rsum)) in pairs.zip(out) {
            let (i, j) = (i as usize, j as usize);
            // SAFETY: i < j < n for every listed pair, see `contact_rows`.
            let (xi, xj, ri, rj) = unsafe {
                (
                    *p.position.get_unchecked(i),
                    *p.position.get_unchecked(j),
                    *p.radius.get_unchecked(i),
                    *p.radius.get_unchecked(j),
                )
            };
            *d = V::from_space(xj) - V::from_space(xi);
            *dist2 = d.length_squared();
            *rsum = ri + rj;
        }
        let inputs = self.dist2[..n].iter().zip(&self.rsum[..n]);
        let roots = (self.inv_dist[..n].iter_mut().zip(&mut self.delta[..n])).zip(
            self.sqrt_delta[..n]
                .iter_mut()
                .zip(&mut self.fourth_root_delta[..n]),
        );
        for ((&dist2, &rsum), ((inv_dist, delta), (sqrt, fourth_root))) in inputs.zip(roots) {
            let dist = dist2.sqrt();
            *inv_dist = 1.0 / dist;
            let overlap = Overlap::new(rsum - dist);
            (*delta, *sqrt, *fourth_root) = (overlap.delta, overlap.sqrt, overlap.fourth_root);
        }
    }
}

/// Pass 1 of [`hertz_mindlin`] on the listed pairs `pairs` (those whose first member is in the
/// chunk), in list order, then its wall contacts among `near` (the chunk's candidate pairs).
/// Each pair force goes straight to the force and torque of i, and so does minus it (same arm)
/// to j when j is in the chunk; for j beyond it, the force waits in the pair's slot for pass 2.
/// One flat loop over the chunk's pairs, not one per row: rows are short (about 2.4 pairs on
/// the reference bed) and of varying length, so a loop per row mispredicts its exit. The loop
/// runs in blocks of [`BLOCK`] pairs, each first measured as a whole ([`BlockGeometry`]).
///
/// The particle arrays are indexed without bounds checks (`get_unchecked`): the checks cost
/// 24 of 357 instructions per particle-step on the reference bed (cachegrind). This is sound
/// because every pair (i, j) of [`PairConstants`] was checked at its update to have
/// i < j < n (n = the length of every `Bodies` array, see [`Bodies::same_length`]), and `pairs`
/// holds exactly the pairs with i in the chunk `[out.base, out.base + out.force.len())`, so
/// i - base and, when j < chunk_end, j - base index the chunk's force and torque.
#[inline(always)]
fn contact_rows<V: ContactSpace>(
    inp: &RowInputs,
    out: &mut RowOutputs,
    pairs: Range<usize>,
    near: &[(u32, u16, ContactConstants)],
) {
    let (p, nw) = (inp.p.same_length(), inp.walls.len());
    let ratio = inp.model.tangential_damping_ratio;
    let chunk_end = out.base + out.force.len();
    let force = &mut *out.force;
    let torque = &mut out.torque[..force.len()];
    // SAFETY (every `get_unchecked*` below): the indices are in bounds, see the doc comment.
    let (velocity, angular_velocity, radius) = (p.velocity, p.angular_velocity, p.radius);
    let mut geometry = BlockGeometry::<V>::default();
    let blocks = inp.first[pairs.clone()]
        .chunks(BLOCK)
        .zip(inp.second[pairs.clone()].chunks(BLOCK))
        .zip(out.history.chunks_mut(BLOCK))
        .zip(out.pair_force.chunks_mut(BLOCK))
        .zip(inp.constants[pairs].chunks(BLOCK));
    for ((((first, second), history), pair_force), constants) in blocks {
        geometry.measure(&p, first, second);
        let members = first.iter().zip(second).zip(geometry.pairs(first.len()));
        let slots = history.iter_mut().zip(pair_force.iter_mut());
        for (((&i, &j), g), ((h, pair_force), k)) in members.zip(slots.zip(constants)) {
            let (i, j) = (i as usize, j as usize);
            debug_assert!(out.base <= i && i < j && j < p.position.len() && i < chunk_end);
            if g.dist2 >= g.rsum * g.rsum {
                out.tally
                    .separate(h, i, Partner::Particle(j as u32), inp.record_ends);
                if j >= chunk_end {
                    *pair_force = PairForce::default();
                }
                continue;
            }
            let nrm = g.d * g.inv_dist;
            let (ri, rj) = unsafe { (*radius.get_unchecked(i), *radius.get_unchecked(j)) };
            let (wi, wj, vi, vj) = unsafe {
                (
                    *angular_velocity.get_unchecked(i),
                    *angular_velocity.get_unchecked(j),
                    *velocity.get_unchecked(i),
                    *velocity.get_unchecked(j),
                )
            };
            let spin = V::spin_from_space(wi) * ri + V::spin_from_space(wj) * rj;
            let v_c = V::from_space(vj) - V::from_space(vi) - V::spin_cross(spin, nrm);
            let mut spring = V::from_space(h.tangential_force);
            let res = hertz_mindlin_force(k, ratio, g.overlap, nrm, v_c, inp.dt, &mut spring);
            h.tangential_force = spring.to_space();
            out.tally.touch(
                h,
                res.area,
                i,
                Partner::Particle(j as u32),
                inp.record_gains,
            );
            let li = i - out.base;
            unsafe {
                res.force.add_to_space(force.get_unchecked_mut(li));
                V::spin_add_to_space(res.arm * ri, torque.get_unchecked_mut(li));
            }
            if j < chunk_end {
                let lj = j - out.base;
                unsafe {
                    (-res.force).add_to_space(force.get_unchecked_mut(lj));
                    V::spin_add_to_space(res.arm * rj, torque.get_unchecked_mut(lj));
                }
            } else {
                *pair_force = PairForce {
                    force: res.force.to_space(),
                    arm: V::spin_to_space(res.arm),
                };
            }
        }
    }
    for (i, w, k) in near {
        let (i, w) = (*i as usize, *w as usize);
        let wall = &inp.walls[w];
        let h = &mut out.wall_history[(i - out.base) * nw + w];
        let ri = p.radius[i];
        let delta = ri - wall.distance(p.position[i]);
        if delta <= 0.0 {
            out.tally
                .separate(h, i, Partner::Wall(w as u16), inp.record_ends);
            continue;
        }
        let nrm = -V::from_space(wall.normal);
        let spin_i = V::spin_from_space(p.angular_velocity[i]) * ri;
        let v_c = -(V::from_space(p.velocity[i]) + V::spin_cross(spin_i, nrm));
        let mut spring = V::from_space(h.tangential_force);
        let res = hertz_mindlin_force(k, ratio, Overlap::new(delta), nrm, v_c, inp.dt, &mut spring);
        h.tangential_force = spring.to_space();
        out.tally
            .touch(h, res.area, i, Partner::Wall(w as u16), inp.record_gains);
        res.force.add_to_space(&mut force[i - out.base]);
        V::spin_add_to_space(res.arm * ri, &mut torque[i - out.base]);
    }
}

/// Pass 1 of [`hertz_mindlin`] over all chunks, in the space `V`.
fn contact_forces<V: ContactSpace>(
    (model, dt, walls, list, wall_history, p, events, stats, constants): ContactArgs,
) {
    let n = p.len();
    let nw = walls.walls.len();
    if wall_history.history.len() != n * nw {
        *wall_history = WallContactHistory::new(n * nw);
    }
    if wall_history.near_build != list.builds {
        wall_history.update_near(model, list, p, &walls.walls);
    }
    if constants.build != list.builds || constants.particles != n {
        constants.update(model, list, p);
    }
    events.ended.clear();
    events.area_gains.clear();

    // Pass 1, rows in fixed chunks (see `contact_rows`): chunk c holds the pairs whose first
    // member is in its particle range.
    let first = &constants.first;
    assert_eq!(
        list.history.len(),
        first.len(),
        "pair histories out of step with the list"
    );
    let particle_bounds: Vec<usize> = chunk_ranges(n).iter().map(|r| r.start).chain([n]).collect();
    let pair_bounds: Vec<usize> = particle_bounds
        .iter()
        .map(|&b| first.partition_point(|&i| (i as usize) < b))
        .collect();
    let wall_bounds: Vec<usize> = particle_bounds.iter().map(|b| b * nw).collect();
    let near = &wall_history.near;
    let near_bounds: Vec<usize> = particle_bounds
        .iter()
        .map(|&b| near.partition_point(|&(i, _, _)| (i as usize) < b))
        .collect();
    let (bodies, force, torque) = Bodies::split(p);
    let inp = RowInputs {
        model,
        dt,
        walls: &walls.walls,
        p: bodies,
        first,
        second: &constants.second,
        constants: &constants.constants,
        record_ends: events.record_ends,
        record_gains: events.record_area_gains,
    };
    let tallies: Vec<ChunkTally> = split_at_bounds(&mut list.history, &pair_bounds)
        .into_iter()
        .zip(split_at_bounds(&mut list.pair_force, &pair_bounds))
        .zip(split_at_bounds(&mut *force, &particle_bounds))
        .zip(split_at_bounds(&mut *torque, &particle_bounds))
        .zip(split_at_bounds(&mut wall_history.history, &wall_bounds))
        .zip(particle_bounds.windows(2))
        .zip(pair_bounds.windows(2).zip(near_bounds.windows(2)))
        .collect::<Vec<_>>()
        .into_par_iter()
        .with_min_len(thread_share(particle_bounds.len() - 1))
        .map(
            |((((((history, pair_force), force), torque), wall_history), rows), (pairs, nb))| {
                let mut out = RowOutputs {
                    base: rows[0],
                    history,
                    pair_force,
                    force,
                    torque,
                    wall_history,
                    tally: ChunkTally::default(),
                };
                contact_rows::<V>(&inp, &mut out, pairs[0]..pairs[1], &near[nb[0]..nb[1]]);
                out.tally
            },
        )
        .collect();

    // Pass 2, the forces of the pairs whose second member is in a later chunk, reaches the
    // integrator through the force contract (`forces::StepForces`), saving a parallel loop.
    list.cross_chunk_pending = true;

    stats.particle_contacts = 0;
    stats.wall_contacts = 0;
    for t in tallies {
        stats.particle_contacts += t.touching;
        stats.particle_collisions += t.begun;
        stats.wall_contacts += t.wall_touching;
        stats.wall_collisions += t.wall_begun;
        events.ended.extend(t.ended);
        events.area_gains.extend(t.gains);
    }
}

/// Pass 2 of [`hertz_mindlin`] for the particles `start..start + force.len()` (one chunk of the
/// parallel loops): adds to each particle j the forces of the pairs from earlier chunks in which
/// it is the second member (stored by pass 1 in [`NeighbourList::pair_force`]), -F and
/// R_j n x F, in list order (the same order on any thread count). It is the contact part of
/// [`StepForces::apply`](crate::forces::StepForces::apply), which an integrator calls on the
/// chunk it is about to advance, so that this pass needs no parallel loop of its own.
pub(crate) fn add_pending_reactions(
    list: &NeighbourList,
    radius: &[f64],
    planar: bool,
    start: usize,
    force: &mut [DVec3],
    torque: &mut [DVec3],
) {
    if planar {
        cross_chunk_forces::<DVec2>(list, radius, start, force, torque);
    } else {
        cross_chunk_forces::<DVec3>(list, radius, start, force, torque);
    }
}

/// [`add_pending_reactions`] in the space `V`.
fn cross_chunk_forces<V: ContactSpace>(
    list: &NeighbourList,
    radius: &[f64],
    start: usize,
    force: &mut [DVec3],
    torque: &mut [DVec3],
) {
    let (particle, column_start) = (&list.column_particle, &list.column_start);
    let first = particle.partition_point(|&j| (j as usize) < start);
    let last = particle.partition_point(|&j| (j as usize) < start + force.len());
    for e in first..last {
        let j = particle[e] as usize;
        let (mut f, mut arm) = (V::ZERO, V::SPIN_ZERO);
        for &slot in &list.column_pair[column_start[e] as usize..column_start[e + 1] as usize] {
            let pf = &list.pair_force[slot as usize];
            f += V::from_space(pf.force);
            arm += V::spin_from_space(pf.arm);
        }
        (-f).add_to_space(&mut force[j - start]);
        V::spin_add_to_space(arm * radius[j], &mut torque[j - start]);
    }
}
