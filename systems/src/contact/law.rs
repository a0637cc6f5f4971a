//! The contact law of one pair: Hertz normal force with Tsuji damping, Mindlin-Deresiewicz
//! tangential spring with Coulomb friction, and the material constants it is built from
//! (docs/physics.md section 2). Written once for the plane ([`DVec2`]) and the space ([`DVec3`])
//! through [`ContactSpace`].

use super::HertzMindlinParams;
use crate::parallel::CHUNK;
use crate::state::*;
use bevy_ecs::prelude::*;
use glam::{DVec2, DVec3};
use serde::{Deserialize, Serialize};
use std::ops::{Add, AddAssign, Mul, MulAssign, Neg, Sub};

/// Longest contact [`tsuji_restitution`] integrates, in its units (the undamped contact lasts
/// ~3.2): a contact not ended by then counts as not rebounding (e = 0).
const TSUJI_MAX_DURATION: f64 = 100.0;

/// Restitution of a Hertz contact with Tsuji damping of prefactor `alpha`. With
/// eta_n = alpha sqrt(m* k_n) the impact reduces to x'' = -x^(3/2) - alpha x^(1/4) x' (x the
/// overlap in units of any reference overlap), so e depends on alpha only; this integrates that
/// equation (RK4 with step 2e-3 of a contact lasting ~3.2: error ~1e-10, the same unclipped force
/// law as the contact kernel) from x = 0, x' = 1 to separation and returns -x'(end). The
/// rebound fades with alpha (e = 0.0019 at alpha = 2 after a contact of 12.4) and the contact
/// lengthens without bound (e = 8e-8 after 100 at alpha = 2.196): a contact not ended within
/// [`TSUJI_MAX_DURATION`] returns e = 0.
pub fn tsuji_restitution(alpha: f64) -> f64 {
    let accel = |x: f64, v: f64| {
        let x = x.max(0.0);
        -x * x.sqrt() - alpha * x.sqrt().sqrt() * v
    };
    let (mut x, mut v, h) = (0.0f64, 1.0f64, 2e-3);
    for _ in 0..(TSUJI_MAX_DURATION / h) as usize {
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
    0.0
}

/// Tsuji damping prefactor alpha for a coefficient of restitution e in (0, 1]: the inverse of
/// [`tsuji_restitution`] by bisection (alpha(1) = 0). Terminates for every e > 0 (the
/// restitution is 0 beyond alpha ~2.2); `hertz_mindlin` accepts e >= 0.01 (alpha 1.85, a
/// contact of 8.4, 2.6 undamped contact times).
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
    /// The bit patterns of the five constants: equal exactly when the constants are.
    pub fn bits(&self) -> [u64; 5] {
        [
            self.normal,
            self.damping,
            self.tangential,
            self.friction,
            self.area,
        ]
        .map(f64::to_bits)
    }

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
    /// Particles per chunk of the contact pass for `n` particles, a multiple of [`CHUNK`]: a pair
    /// whose members lie in two chunks waits for pass 2 (its force stored, then gathered), so a
    /// chunk should hold several of the particle layers the cell order stacks (see
    /// `cell_grid`). A quasi-2D layer is a row of about 40 particles, so [`CHUNK`] holds six; a
    /// 3D layer holds hundreds to thousands, so a 3D chunk is an eighth of the bed, at least
    /// [`CHUNK`] and at most 32 [`CHUNK`] (on the 24 000-particle slab: 2816 particles, six
    /// layers, against one half-layer for [`CHUNK`]). A function of `n` alone, so the same on
    /// any thread count.
    fn contact_chunk(n: usize) -> usize;
}

impl ContactSpace for DVec3 {
    type Spin = DVec3;
    const ZERO: Self = DVec3::ZERO;
    const SPIN_ZERO: DVec3 = DVec3::ZERO;
    #[inline(always)]
    fn contact_chunk(n: usize) -> usize {
        (n / 8 / CHUNK).clamp(1, 32) * CHUNK
    }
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
    fn contact_chunk(_n: usize) -> usize {
        CHUNK
    }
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
