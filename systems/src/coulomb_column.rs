//! `coulomb_column`: the electrostatic force on every particle from every charge in the column
//! and from the charge they induce on the grounded conducting walls (phi = 0 on them), by the
//! particle-particle particle-mesh (P3M) split of Hockney & Eastwood, as used for fluidized beds
//! in conducting walls by Kolehmainen, Ozel, Boyce & Sundaresan (AIChE J. 62, 2282, 2016).
//! Method, checks and measured errors: docs/electrostatics.md.
//!
//! Each point charge q is split into a Gaussian cloud of standard deviation sigma (the long
//! range, smooth) and the point charge minus that cloud (the short range, zero beyond a few
//! sigma). With alpha = 1 / (sqrt(2) sigma):
//!
//! - **Long range**: the potential phi_L of the Gaussian clouds with phi_L = 0 on every
//!   conducting wall, from the Poisson equation -eps0 lap phi_L = rho_sigma on a mesh whose faces
//!   are the conducting walls (Dirichlet, exact) or, on an open side (the top of the column, a
//!   non-conducting wall), a grounded face `open_margin` column widths beyond the outermost
//!   particle (the error of that face decays as exp(-2 pi d / W) between walls W apart, d its
//!   distance to the charge: measured in docs/electrostatics.md). Solved by sine transforms
//!   (DST-I, one complex FFT of length 2N for two lines, `rustfft`): for the sine mode of wave
//!   vector k the Green's function of a point evaluation of the potential is
//!   - 3D: G(k) = exp(-k^2 sigma^2 / 2) / (eps0 k^2) [V m^3 / C per unit density];
//!   - quasi-2D (charges in the plane z = 0, free space in z, walls infinite in z; exact, no
//!     mesh in z): G(k) = erfc(k sigma / sqrt 2) / (2 eps0 k) [V m^2 / C per surface density],
//!     the mode's potential e^(-k|z|) / (2 eps0 k) averaged over the cloud's z-profile.
//!
//!   The charges are assigned to the mesh nodes and the field interpolated back with the same
//!   scheme ([`Assignment`]: CIC, 2nd order, or TSC, 3rd order), whose transfer function
//!   W(k) = prod_a sinc(k_a h_a / 2)^p is divided out twice (assignment and interpolation);
//!   E = -grad phi_L at the nodes spectrally (ik differentiation: the cosine series of the
//!   derivative along the axis, sine series along the others). The mesh charge of a node beyond
//!   a face is its odd image (phi = 0 on the face). F_L,i = q_i E_L(x_i).
//! - **Short range**: the exact Coulomb force minus the mesh's representation of the pair (the
//!   force of a point charge on a Gaussian cloud), for r < r_s:
//!   F_ij = q_i q_j / (4 pi eps0 r^2) [erfc(alpha r) + 2 alpha r / sqrt(pi) exp(-alpha^2 r^2)] n_ij
//!   (force on j), for the pairs of particles and for each particle with the images, within r_s,
//!   of itself and of its partners in the conducting walls (charge -q per reflection, +q for the
//!   double reflection in a corner): the mesh holds the smooth part of the images too. With
//!   r_s = sqrt(2) xi sigma (`split` xi) the neglected short-range force is below
//!   erfc(xi) + 2 xi exp(-xi^2) / sqrt(pi) of the Coulomb force at r_s (4.4e-4 for xi = 3).
//!   The bracket is tabulated in r^2 (linear interpolation, [`TABLE_INTERVALS`] intervals: error
//!   below 1e-6 of the Coulomb force).
//!
//! The walls carry the reaction: [`ColumnState::wall_reaction`] = -sum_i F_i (the particles'
//! total electrostatic force is what the induced charge exerts on them). The induced charge of
//! each mesh face ([`ColumnState::face_charge`]) is -eps0 times the flux of E_L through it, plus,
//! on the wall nearest to a charge q within a few sigma of conducting walls, the induced charge
//! of its short-range part, -q (1 - prod_a erf(s_a / (sqrt(2) sigma))) (the part of its cloud
//! that the walls' images cancel, s_a its distances to the walls), so that Gauss's law reads
//! sum over the conducting faces = -(charge of the particles) - what the open faces take.
//!
//! Multi-rate like `coulomb_cutoff`: recomputed every `every` steps, the force held
//! ([`HeldForces`]) in between. Every sum runs in a fixed order (assignment in particle order,
//! pair forces in the fixed chunks of the [`CoulombList`] reduced in chunk order, transforms line
//! by line): the forces are bit-identical on any thread count.

use crate::EPSILON_0;
use crate::Params;
use crate::electrostatics::{CHUNK, COULOMB_CONSTANT, CoulombList, Cutoff, due};
use crate::parallel::thread_share;
use crate::renumber::{Permutation, Renumber};
use crate::state::{Clock, HeldForces, Particles, Walls};
use bevy_ecs::prelude::*;
use glam::DVec3;
use rayon::prelude::*;
use rustfft::num_complex::Complex;
use rustfft::{Fft, FftPlanner};
use serde::{Deserialize, Serialize};
use std::f64::consts::{PI, SQRT_2};
use std::sync::Arc;

/// Intervals of the short-range table over r^2 in [0, r_s^2].
pub const TABLE_INTERVALS: usize = 8192;

/// Charge assignment and field interpolation scheme (Hockney & Eastwood): the weight of a node
/// is the overlap of a cell-sized cloud of this shape with the node's cell.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum Assignment {
    /// Cloud in cell: linear weights on the 2 nearest nodes per axis, 2nd order.
    Cic,
    /// Triangular-shaped cloud: quadratic weights on the 3 nearest nodes per axis, 3rd order
    /// (the default: on the reference study's beds, at the same mesh, a fifth to a sixth of
    /// CIC's force error for about the same time; docs/electrostatics.md).
    #[default]
    Tsc,
}

impl Assignment {
    /// Order p of the scheme (nodes per axis; the transfer function is sinc(k h / 2)^p).
    pub fn order(self) -> i32 {
        match self {
            Assignment::Cic => 2,
            Assignment::Tsc => 3,
        }
    }

    /// The first node and the weights (up to 3) of a point at mesh coordinate u (in [0, N]).
    #[inline]
    fn weights(self, u: f64) -> (i64, [f64; 3]) {
        match self {
            Assignment::Cic => {
                let i = u.floor();
                let f = u - i;
                (i as i64, [1.0 - f, f, 0.0])
            }
            Assignment::Tsc => {
                let c = (u + 0.5).floor();
                let d = u - c;
                (
                    c as i64 - 1,
                    [
                        0.5 * (0.5 - d) * (0.5 - d),
                        0.75 - d * d,
                        0.5 * (0.5 + d) * (0.5 + d),
                    ],
                )
            }
        }
    }
}

/// Parameters of the `coulomb_column` system.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Params)]
#[serde(default, deny_unknown_fields)]
pub struct CoulombColumn {
    /// Mesh spacing h: `Radii(k)` (k x the largest particle radius) or `Absolute(metres)`; the
    /// number of cells along an axis is rounded up to one with no prime factor above 5 (fast
    /// transforms), so between two parallel conducting walls the spacing is at most h.
    #[param(unit = "-/m", default = Cutoff::Radii(1.0))]
    pub mesh_spacing: Cutoff,
    /// Short-range radius r_s: `Radii(k)` or `Absolute(metres)`.
    #[param(unit = "-/m", default = Cutoff::Radii(6.0))]
    pub short_range: Cutoff,
    /// xi = r_s / (sqrt(2) sigma): the Gaussian width sigma of the split follows from r_s (3: the
    /// neglected short-range force is below 4.4e-4 of Coulomb's at r_s).
    #[param(unit = "-", default = 3.0, above = 0.0)]
    pub split: f64,
    /// Charge assignment / field interpolation: `Cic` (2nd order) or `Tsc` (3rd order).
    #[param(unit = "-", default = Assignment::Tsc)]
    pub assignment: Assignment,
    /// Distance of the grounded face of an open side beyond the outermost particle.
    #[param(unit = "column widths", default = 1.0, above = 0.0)]
    pub open_margin: f64,
    /// Verlet skin of the short-range list as a fraction of r_s.
    #[param(unit = "-", default = 0.1, above = 0.0)]
    pub skin_fraction: f64,
}

impl CoulombColumn {
    /// The checks the ranges of [`Params`] cannot state: the lengths inside their enums.
    pub fn validate(&self) -> Result<(), String> {
        self.mesh_spacing
            .validate()
            .map_err(|m| m.replace("`cutoff`", "`mesh_spacing`"))?;
        self.short_range
            .validate()
            .map_err(|m| m.replace("`cutoff`", "`short_range`"))
    }
}

/// The conducting walls along one axis: the planes x_a = lo and x_a = hi \[m\] (None: open).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct AxisWalls {
    pub lo: Option<f64>,
    pub hi: Option<f64>,
}

/// The grounded conducting walls of the column as planes normal to the axes.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ColumnWalls {
    pub axes: [AxisWalls; 3],
    /// Quasi-2D: charges in the plane z = 0, free space along z (mesh in x and y only).
    pub planar: bool,
}

impl ColumnWalls {
    /// The conducting walls of `walls` (non-conducting walls carry no charge and are transparent
    /// to the field); each must be normal to an axis, at most one per axis and side.
    pub fn new(walls: &Walls, planar: bool) -> Result<Self, String> {
        let mut axes = [AxisWalls::default(); 3];
        for w in walls.walls.iter().filter(|w| w.conductive) {
            let a = (0..3).find(|&a| w.normal[a].abs() == 1.0).ok_or(format!(
                "conducting wall `{}` is not normal to an axis (normal {:?})",
                w.name, w.normal
            ))?;
            if planar && a == 2 {
                return Err(format!("conducting wall `{}` along z in quasi-2D", w.name));
            }
            let (slot, plane) = if w.normal[a] > 0.0 {
                (&mut axes[a].lo, w.offset)
            } else {
                (&mut axes[a].hi, -w.offset)
            };
            if slot.replace(plane).is_some() {
                return Err(format!("two conducting walls on one side (`{}`)", w.name));
            }
        }
        Ok(ColumnWalls { axes, planar })
    }

    /// Number of mesh axes: 2 in quasi-2D, 3 in 3D.
    fn mesh_axes(&self) -> usize {
        if self.planar { 2 } else { 3 }
    }
}

/// One face of the mesh box: its induced charge.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct FaceCharge {
    /// Axis (0 = x, 1 = y, 2 = z) and side (false: lo, true: hi).
    pub axis: usize,
    pub hi: bool,
    /// A conducting wall (else the grounded face of an open side).
    pub conducting: bool,
    /// Induced charge \[C\] (quasi-2D: integrated over z).
    pub charge: f64,
}

/// State of the `coulomb_column` system: its resolved parameters, the short-range list and the
/// force of the last update. Persisted in checkpoints (a restart continues bit-identically).
#[derive(Resource, Clone, Debug, Default, Serialize, Deserialize)]
pub struct ColumnState {
    /// Update period k [DEM steps].
    pub every: u64,
    pub walls: ColumnWalls,
    /// Mesh spacing h \[m\] (the largest).
    pub spacing: f64,
    /// Short-range radius r_s \[m\].
    pub short_range: f64,
    /// Gaussian width sigma of the split \[m\].
    pub sigma: f64,
    pub assignment: Assignment,
    /// Distance of an open side's grounded face beyond the outermost particle \[m\].
    pub margin: f64,
    /// Half Verlet list of the short-range pairs (cut-off r_s).
    pub list: CoulombList,
    /// Electrostatic force of the last update, by particle index \[N\].
    pub force: Vec<DVec3>,
    /// Force of the particles' charges on the walls (their induced charge) at the last update:
    /// -sum_i F_i \[N\].
    pub wall_reaction: DVec3,
    /// Induced charge of each mesh face at the last update.
    pub face_charge: Vec<FaceCharge>,
    /// Mesh intervals per axis at the last update.
    pub mesh: Vec<usize>,
    /// Number of updates so far.
    pub updates: u64,
    #[serde(skip)]
    cache: SolverCache,
}

/// Derived data reused across updates (not persisted): FFT plans, the Green's function of the
/// current mesh and the short-range table.
#[derive(Clone, Default)]
struct SolverCache {
    ffts: Vec<(usize, Arc<dyn Fft<f64>>)>,
    /// The mesh (intervals, spacings) `green` is for, and G(k) / W(k)^2 times the normalisation.
    green_for: (Vec<usize>, Vec<f64>),
    green: Vec<f64>,
    /// Per mode: its wave vector \[1/m\].
    wave: Vec<[f64; 3]>,
    /// The modes that induce charge on some face, with their induced charge per unit sine
    /// coefficient on the faces (lo, hi) of each axis (see [`ColumnState::prepare_green`]).
    face_weight: Vec<(u32, [[f64; 2]; 3])>,
    /// Short-range fraction of the Coulomb force against r^2 (see the module docs).
    table: Vec<f64>,
    table_step: f64,
}

impl std::fmt::Debug for SolverCache {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SolverCache").finish_non_exhaustive()
    }
}

/// The mesh of one update: per mesh axis the lower face \[m\], the spacing \[m\] and the number
/// of intervals N (nodes 0..=N, the unknowns at 1..N-1).
struct Mesh {
    lo: Vec<f64>,
    h: Vec<f64>,
    n: Vec<usize>,
}

impl Mesh {
    /// The mesh over the column: conducting walls are faces; an open side's face lies `margin`
    /// beyond the outermost particle.
    fn fit(walls: &ColumnWalls, p: &Particles, spacing: f64, margin: f64) -> Mesh {
        let d = walls.mesh_axes();
        let (mut lo, mut h, mut n) = (Vec::new(), Vec::new(), Vec::new());
        for a in 0..d {
            let (min, max) = p
                .position
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), x| {
                    (lo.min(x[a]), hi.max(x[a]))
                });
            let w = walls.axes[a];
            let start = w.lo.unwrap_or(min - margin);
            let end = w.hi.unwrap_or(max + margin);
            let cells = smooth((((end - start) / spacing).ceil() as usize).max(2));
            let (l, s) = match (w.lo, w.hi) {
                (Some(_), Some(_)) => (start, (end - start) / cells as f64),
                (None, Some(_)) => (end - cells as f64 * spacing, spacing),
                _ => (start, spacing),
            };
            lo.push(l);
            h.push(s);
            n.push(cells);
        }
        Mesh { lo, h, n }
    }

    /// Unknowns per axis (N - 1).
    fn inner(&self) -> Vec<usize> {
        self.n.iter().map(|&n| n - 1).collect()
    }

    /// Mesh coordinate of x along axis a, clamped to [0, N].
    #[inline]
    fn coordinate(&self, x: DVec3, a: usize) -> f64 {
        ((x[a] - self.lo[a]) / self.h[a]).clamp(0.0, self.n[a] as f64)
    }
}

/// The least N >= `n` whose FFT length 2N has no prime factor above 5 (fast transforms).
fn smooth(n: usize) -> usize {
    (n..)
        .find(|&m| {
            let mut r = m;
            for f in [2, 3, 5] {
                while r % f == 0 {
                    r /= f;
                }
            }
            r == 1
        })
        .unwrap_or(n)
}

/// Node j of an axis with N intervals as an unknown (index j - 1) and the sign of its odd image
/// (phi = 0 on the faces j = 0 and j = N): None on a face.
#[inline]
fn fold(j: i64, n: usize) -> Option<(usize, f64)> {
    let n = n as i64;
    if j < 0 {
        fold(-j, n as usize).map(|(k, s)| (k, -s))
    } else if j > n {
        fold(2 * n - j, n as usize).map(|(k, s)| (k, -s))
    } else if j == 0 || j == n {
        None
    } else {
        Some(((j - 1) as usize, 1.0))
    }
}

/// Node j (in -1..=N+1) of an axis with N intervals as an index of a field component that is
/// `even` across the faces (the component normal to them: nodes 0..=N, index j) or odd (nodes
/// 1..N-1, index j - 1; None on a face), and the sign of its image.
#[inline]
fn parity(j: i64, n: usize, even: bool) -> Option<(usize, f64)> {
    if !even {
        return fold(j, n);
    }
    let n = n as i64;
    let k = if j < 0 {
        -j
    } else if j > n {
        2 * n - j
    } else {
        j
    };
    Some((k as usize, 1.0))
}

/// A reflection of space in conducting walls: x' = flip(x) + shift, charge sign (-1)^flips.
#[derive(Clone, Copy, Debug)]
struct Reflection {
    flip: DVec3,
    shift: DVec3,
    sign: f64,
}

impl Reflection {
    #[inline]
    fn apply(&self, x: DVec3) -> DVec3 {
        self.flip * x + self.shift
    }
}

/// The reflections (at least one wall) composed of the walls in `mask` (bit 2a: the lo wall of
/// axis a, bit 2a + 1: the hi wall; at most one per axis is used at a time).
fn reflections(walls: &ColumnWalls, mask: u8, mut f: impl FnMut(Reflection)) {
    let options = |a: usize| -> [Option<Option<f64>>; 3] {
        let w = walls.axes[a];
        [
            Some(None),
            w.lo.filter(|_| mask & (1 << (2 * a)) != 0).map(Some),
            w.hi.filter(|_| mask & (1 << (2 * a + 1)) != 0).map(Some),
        ]
    };
    let (ox, oy, oz) = (options(0), options(1), options(2));
    for px in ox.iter().flatten() {
        for py in oy.iter().flatten() {
            for pz in oz.iter().flatten() {
                let planes = [*px, *py, *pz];
                if planes.iter().all(Option::is_none) {
                    continue;
                }
                let mut r = Reflection {
                    flip: DVec3::ONE,
                    shift: DVec3::ZERO,
                    sign: 1.0,
                };
                for (a, plane) in planes.iter().enumerate() {
                    if let Some(c) = plane {
                        r.flip[a] = -1.0;
                        r.shift[a] = 2.0 * c;
                        r.sign = -r.sign;
                    }
                }
                f(r);
            }
        }
    }
}

/// Short-range fraction of the Coulomb force at distance r:
/// erfc(alpha r) + 2 alpha r / sqrt(pi) exp(-alpha^2 r^2).
pub fn short_range_fraction(r: f64, sigma: f64) -> f64 {
    let ar = r / (SQRT_2 * sigma);
    libm::erfc(ar) + 2.0 * ar / PI.sqrt() * (-ar * ar).exp()
}

impl ColumnState {
    /// The state of `params` (`Radii` resolved with the largest particle radius \[m\], the open
    /// margin with the column width \[m\]) for the conducting `walls`, updated every `every`
    /// steps.
    pub fn new(
        params: &CoulombColumn,
        walls: ColumnWalls,
        max_radius: f64,
        column_width: f64,
        every: u64,
    ) -> Self {
        let short_range = params.short_range.resolve(max_radius);
        ColumnState {
            every: every.max(1),
            walls,
            spacing: params.mesh_spacing.resolve(max_radius),
            short_range,
            sigma: short_range / (SQRT_2 * params.split),
            assignment: params.assignment,
            margin: params.open_margin * column_width,
            list: CoulombList::new(short_range, params.skin_fraction * short_range),
            ..Default::default()
        }
    }

    /// Recomputes [`ColumnState::force`], the wall reaction and the face charges at the current
    /// positions and charges.
    pub fn update(&mut self, p: &Particles) {
        let n = p.len();
        self.force.clear();
        self.force.resize(n, DVec3::ZERO);
        self.face_charge.clear();
        self.wall_reaction = DVec3::ZERO;
        if n > 0 {
            self.long_range(p);
            self.book_short_range_induced_charge(p);
            self.short_range_forces(p);
            self.wall_reaction = -self.force.iter().copied().sum::<DVec3>();
        }
        self.updates += 1;
    }

    /// Adds the induced charge of the short-range part to the face of the nearest conducting
    /// wall: the mesh holds, of a charge q at distances s_a from the conducting walls of the axes
    /// a, the part q prod_a erf(s_a / (sqrt(2) sigma)) inside the column (its cloud less the
    /// cloud's images); the rest, q - that, lies within a few sigma of the walls with a field of
    /// short range, and induces minus itself on the wall.
    fn book_short_range_induced_charge(&mut self, p: &Particles) {
        let reach = 6.0 * self.sigma;
        for (x, &q) in p.position.iter().zip(&p.charge) {
            let (mut inside, mut nearest) = (1.0, (f64::INFINITY, 0usize, false));
            for a in 0..3 {
                let w = self.walls.axes[a];
                for (hi, s) in [
                    (false, w.lo.map(|c| x[a] - c)),
                    (true, w.hi.map(|c| c - x[a])),
                ] {
                    if let Some(s) = s.filter(|&s| s < reach) {
                        inside *= libm::erf(s / (SQRT_2 * self.sigma));
                        if s < nearest.0 {
                            nearest = (s, a, hi);
                        }
                    }
                }
            }
            if nearest.0 < reach
                && let Some(face) = self
                    .face_charge
                    .iter_mut()
                    .find(|f| f.axis == nearest.1 && f.hi == nearest.2)
            {
                face.charge -= q * (1.0 - inside);
            }
        }
    }

    /// Only the mesh part F_L (for tests and the error study).
    pub fn long_range_only(&mut self, p: &Particles) -> Vec<DVec3> {
        self.force.clear();
        self.force.resize(p.len(), DVec3::ZERO);
        self.long_range(p);
        std::mem::take(&mut self.force)
    }

    /// Induced charge of the conducting walls at the last update \[C\].
    pub fn induced_wall_charge(&self) -> f64 {
        self.face_charge
            .iter()
            .filter(|f| f.conducting)
            .map(|f| f.charge)
            .sum()
    }

    fn fft(&mut self, len: usize) -> Arc<dyn Fft<f64>> {
        if let Some((_, f)) = self.cache.ffts.iter().find(|(l, _)| *l == len) {
            return f.clone();
        }
        let f = FftPlanner::new().plan_fft_forward(len);
        self.cache.ffts.push((len, f.clone()));
        f
    }

    /// G(k) / W(k)^2 with the transforms' normalisation, the wave vectors and the face
    /// weights, for `mesh` (cached). The induced charge of a face is -eps0 times the flux of the
    /// smoothed field through it: per sine coefficient c_k of the charge density (the assigned
    /// charge divided by W(k)), with the mode's potential c_k G_s(k), G_s = exp(-k^2 sigma^2 / 2)
    /// / (eps0 k^2) (z-integrated in quasi-2D),
    /// Q(lo face of a) = -eps0 c_k G_s(k) k_a prod_{b != a} L_b (1 - (-1)^m_b) / (m_b pi),
    /// Q(hi face of a) = (-1)^(m_a + 1) Q(lo face of a).
    fn prepare_green(&mut self, mesh: &Mesh) {
        if self.cache.green_for == (mesh.n.clone(), mesh.h.clone()) {
            return;
        }
        let d = mesh.n.len();
        let inner = mesh.inner();
        let total: usize = inner.iter().product();
        let (sigma, p) = (self.sigma, self.assignment.order());
        let planar = self.walls.planar;
        let length: Vec<f64> = (0..d).map(|a| mesh.n[a] as f64 * mesh.h[a]).collect();
        let norm: f64 = length.iter().map(|l| 2.0 / l).product();
        let mut green = vec![0.0; total];
        let mut wave = vec![[0.0; 3]; total];
        let mut face_weight = Vec::new();
        for (idx, (g, kv)) in green.iter_mut().zip(wave.iter_mut()).enumerate() {
            let (mut k2, mut transfer, mut rest) = (0.0, 1.0, idx);
            let mut m = [0usize; 3];
            for a in 0..d {
                m[a] = rest % inner[a] + 1;
                rest /= inner[a];
                let k = PI * m[a] as f64 / length[a];
                kv[a] = k;
                k2 += k * k;
                let x = 0.5 * k * mesh.h[a];
                transfer *= (x.sin() / x).powi(p);
            }
            let k = k2.sqrt();
            let g_k = if planar {
                libm::erfc(k * sigma / SQRT_2) / (2.0 * EPSILON_0 * k)
            } else {
                (-0.5 * k2 * sigma * sigma).exp() / (EPSILON_0 * k2)
            };
            *g = norm * g_k / (transfer * transfer);
            let smoothed = norm * (-0.5 * k2 * sigma * sigma).exp() / (EPSILON_0 * k2) / transfer;
            let odd = |a: usize| m[a] % 2 == 1;
            let mut weights = [[0.0; 2]; 3];
            let mut any = false;
            for a in (0..d).filter(|&a| (0..d).all(|b| b == a || odd(b))) {
                let mut w = -EPSILON_0 * smoothed * kv[a];
                for b in (0..d).filter(|&b| b != a) {
                    w *= length[b] * 2.0 / (m[b] as f64 * PI);
                }
                weights[a] = [w, if odd(a) { w } else { -w }];
                any = true;
            }
            if any {
                face_weight.push((idx as u32, weights));
            }
        }
        self.cache.green = green;
        self.cache.wave = wave;
        self.cache.face_weight = face_weight;
        self.cache.green_for = (mesh.n.clone(), mesh.h.clone());
    }

    /// Induced charge of every face of the mesh from the sine coefficients `s` of the assigned
    /// charges (weights of [`ColumnState::prepare_green`]).
    fn face_charges(&self, s: &[f64]) -> Vec<FaceCharge> {
        let mut sums = [[0.0f64; 2]; 3];
        for (idx, w) in &self.cache.face_weight {
            let c = s[*idx as usize];
            for (sum, w) in sums.iter_mut().zip(w) {
                sum[0] += c * w[0];
                sum[1] += c * w[1];
            }
        }
        let mut faces = Vec::new();
        for (a, sum) in sums.iter().enumerate().take(self.walls.mesh_axes()) {
            for (side, &charge) in sum.iter().enumerate() {
                let w = self.walls.axes[a];
                faces.push(FaceCharge {
                    axis: a,
                    hi: side == 1,
                    conducting: if side == 0 {
                        w.lo.is_some()
                    } else {
                        w.hi.is_some()
                    },
                    charge,
                });
            }
        }
        faces
    }

    /// Adds F_L,i = q_i E_L(x_i) to the forces and sets the face charges.
    fn long_range(&mut self, p: &Particles) {
        let mesh = Mesh::fit(&self.walls, p, self.spacing, self.margin);
        self.prepare_green(&mesh);
        let d = mesh.n.len();
        let inner = mesh.inner();
        let total: usize = inner.iter().product();
        let scheme = self.assignment;
        let span = scheme.order() as usize;
        let weights = |x: DVec3| -> [(i64, [f64; 3]); 3] {
            let mut w = [(0, [0.0; 3]); 3];
            for (a, w) in w.iter_mut().enumerate().take(d) {
                *w = scheme.weights(mesh.coordinate(x, a));
            }
            w
        };
        // Charge per node (assignment in particle order; odd images beyond the faces).
        let mut rho = vec![0.0; total];
        let stride: Vec<usize> = (0..d).map(|a| inner[..a].iter().product()).collect();
        for (x, &q) in p.position.iter().zip(&p.charge) {
            if q == 0.0 {
                continue;
            }
            let w = weights(*x);
            for_each_node(d, span, |offset| {
                let (mut index, mut weight) = (0, q);
                for a in 0..d {
                    match fold(w[a].0 + offset[a] as i64, mesh.n[a]) {
                        Some((k, s)) => {
                            index += k * stride[a];
                            weight *= s * w[a].1[offset[a]];
                        }
                        None => return,
                    }
                }
                rho[index] += weight;
            });
        }
        let kinds = vec![Line::Sine; d];
        let mut coefficient = self.transform(&rho, &inner, &kinds);
        self.face_charge = self.face_charges(&coefficient);
        for (c, g) in coefficient.iter_mut().zip(&self.cache.green) {
            *c *= g;
        }
        // E_a = -sum_k c_k G(k) k_a cos(k_a x_a) prod_{b != a} sin(k_b x_b) at the nodes 0..=N of
        // axis a and 1..N-1 of the others, then on the nodes -1..=N+1 of every axis by parity
        // (E_a even across the faces normal to a, odd across the others).
        let ext: Vec<usize> = mesh.n.iter().map(|&n| n + 3).collect();
        let ext_stride: Vec<usize> = (0..d).map(|a| ext[..a].iter().product()).collect();
        let mut field = vec![DVec3::ZERO; ext.iter().product()];
        for a in 0..d {
            let scaled: Vec<f64> = coefficient
                .iter()
                .zip(&self.cache.wave)
                .map(|(c, k)| -c * k[a])
                .collect();
            let mut kinds = vec![Line::Sine; d];
            kinds[a] = Line::Cosine;
            let e = self.transform(&scaled, &inner, &kinds);
            let dims: Vec<usize> = (0..d)
                .map(|b| if b == a { mesh.n[b] + 1 } else { inner[b] })
                .collect();
            let e_stride: Vec<usize> = (0..d).map(|b| dims[..b].iter().product()).collect();
            field
                .par_chunks_mut(ext[0])
                .enumerate()
                .for_each(|(line, out)| {
                    let mut base = (0, 1.0);
                    let mut rest = line;
                    for b in 1..d {
                        let j = (rest % ext[b]) as i64 - 1;
                        rest /= ext[b];
                        match parity(j, mesh.n[b], b == a) {
                            Some((k, s)) => base = (base.0 + k * e_stride[b], base.1 * s),
                            None => return,
                        }
                    }
                    for (i0, f) in out.iter_mut().enumerate() {
                        if let Some((k, s)) = parity(i0 as i64 - 1, mesh.n[0], a == 0) {
                            f[a] = base.1 * s * e[base.0 + k * e_stride[0]];
                        }
                    }
                });
        }
        // Interpolation with the assignment's weights.
        self.force
            .par_chunks_mut(CHUNK)
            .enumerate()
            .with_min_len(thread_share(p.len().div_ceil(CHUNK)))
            .for_each(|(c, out)| {
                for (k, f) in out.iter_mut().enumerate() {
                    let i = c * CHUNK + k;
                    let (x, q) = (p.position[i], p.charge[i]);
                    if q == 0.0 {
                        continue;
                    }
                    let w = weights(x);
                    let mut e = DVec3::ZERO;
                    for_each_node(d, span, |offset| {
                        let (mut index, mut weight) = (0, 1.0);
                        for a in 0..d {
                            index += (w[a].0 + offset[a] as i64 + 1) as usize * ext_stride[a];
                            weight *= w[a].1[offset[a]];
                        }
                        e += weight * field[index];
                    });
                    *f += q * e;
                }
            });
        self.mesh = mesh.n;
    }

    /// The transform of `data` (dims `inner`: the unknowns 1..N-1 per axis, axis 0 fastest)
    /// with the line transform `kinds[a]` along axis a (see [`Line`]), unnormalised.
    fn transform(&mut self, data: &[f64], inner: &[usize], kinds: &[Line]) -> Vec<f64> {
        let mut dims = inner.to_vec();
        let mut current = data.to_vec();
        let mut lines_out = Vec::new();
        for &kind in kinds {
            let fft = self.fft(2 * (dims[0] + 1));
            transform_lines(kind, &current, dims[0], &mut lines_out, &*fft);
            dims[0] = kind.output_len(dims[0]);
            current.resize(lines_out.len(), 0.0);
            rotate_axes(&lines_out, &mut current, &dims);
            dims.rotate_left(1);
        }
        current
    }

    /// Adds the short-range pair and image forces.
    fn short_range_forces(&mut self, p: &Particles) {
        let n = p.len();
        let rs = self.short_range;
        if self.cache.table.is_empty() {
            self.cache.table_step = rs * rs / TABLE_INTERVALS as f64;
            self.cache.table = (0..=TABLE_INTERVALS + 1)
                .map(|k| {
                    let r = (k as f64 * self.cache.table_step).sqrt();
                    if k <= TABLE_INTERVALS {
                        short_range_fraction(r, self.sigma)
                    } else {
                        0.0
                    }
                })
                .collect();
        }
        let list = &mut self.list;
        let valid = !list.chunk_start.is_empty()
            && list.order.len() == n
            && list.reference_position.len() == n
            && {
                let half = 0.5 * list.skin;
                list.order
                    .iter()
                    .zip(&list.reference_position)
                    .all(|(&i, x0)| (p.position[i as usize] - *x0).length_squared() <= half * half)
            };
        if !valid {
            list.rebuild(p);
        }
        let list = &self.list;
        let walls = &self.walls;
        // Walls within r_s of each slot (bit 2a: lo of axis a, 2a + 1: hi).
        let near: Vec<u8> = list
            .order
            .iter()
            .map(|&i| {
                let x = p.position[i as usize];
                let mut m = 0u8;
                for a in 0..3 {
                    let w = walls.axes[a];
                    if w.lo.is_some_and(|c| x[a] - c < rs) {
                        m |= 1 << (2 * a);
                    }
                    if w.hi.is_some_and(|c| c - x[a] < rs) {
                        m |= 1 << (2 * a + 1);
                    }
                }
                m
            })
            .collect();
        let (table, inv_step) = (&self.cache.table, 1.0 / self.cache.table_step);
        let rs2 = rs * rs;
        // k_e q_a q_b f(r) / r^3 for r^2 < r_s^2, else 0.
        let coefficient = |qq: f64, r2: f64| -> f64 {
            if r2 >= rs2 || r2 == 0.0 {
                return 0.0;
            }
            let t = r2 * inv_step;
            let k = t as usize;
            let fraction = table[k] + (t - k as f64) * (table[k + 1] - table[k]);
            COULOMB_CONSTANT * qq * fraction / (r2 * r2.sqrt())
        };
        let chunks = list.chunk_start.len().saturating_sub(1);
        let windows: Vec<Vec<DVec3>> = (0..chunks)
            .into_par_iter()
            .with_min_len(thread_share(chunks))
            .map(|c| {
                let start = list.chunk_start[c] as usize;
                let end = list.chunk_start[c + 1] as usize;
                let mut window = vec![DVec3::ZERO; list.window_end[c] as usize - start];
                for a in start..end {
                    let i = list.order[a] as usize;
                    let (xi, qi) = (p.position[i], p.charge[i]);
                    if qi == 0.0 {
                        continue;
                    }
                    let partners =
                        &list.partner[list.row_start[a] as usize..list.row_start[a + 1] as usize];
                    for &b in partners {
                        let b = b as usize;
                        let j = list.order[b] as usize;
                        let (xj, qj) = (p.position[j], p.charge[j]);
                        let d = xj - xi;
                        let f = coefficient(qi * qj, d.length_squared()) * d;
                        window[b - start] += f;
                        window[a - start] -= f;
                        let common = near[a] & near[b];
                        if common != 0 {
                            reflections(walls, common, |r| {
                                let d = xi - r.apply(xj);
                                let fi = coefficient(r.sign * qi * qj, d.length_squared()) * d;
                                window[a - start] += fi;
                                window[b - start] -= r.flip * fi;
                            });
                        }
                    }
                    if near[a] != 0 {
                        reflections(walls, near[a], |r| {
                            let d = xi - r.apply(xi);
                            window[a - start] +=
                                coefficient(r.sign * qi * qi, d.length_squared()) * d;
                        });
                    }
                }
                window
            })
            .collect();
        let mut by_slot = vec![DVec3::ZERO; n];
        for (c, window) in windows.iter().enumerate() {
            let start = list.chunk_start[c] as usize;
            for (s, f) in by_slot[start..start + window.len()].iter_mut().zip(window) {
                *s += *f;
            }
        }
        for (&i, f) in list.order.iter().zip(&by_slot) {
            self.force[i as usize] += *f;
        }
    }
}

/// Calls `f` with every offset in [0, span)^d (axis 0 fastest).
#[inline]
fn for_each_node(d: usize, span: usize, mut f: impl FnMut([usize; 3])) {
    let count = span.pow(d as u32);
    for k in 0..count {
        let mut o = [0usize; 3];
        let mut rest = k;
        for item in o.iter_mut().take(d) {
            *item = rest % span;
            rest /= span;
        }
        f(o);
    }
}

/// A transform along the lines of one axis, from the sine coefficients k = 1..N-1.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Line {
    /// DST-I: y_j = sum_k X_k sin(pi j k / N) at j = 1..N-1 (its own inverse up to 2 / N).
    Sine,
    /// y_j = sum_k X_k cos(pi j k / N) at j = 0..N (the derivative of a sine series).
    Cosine,
}

impl Line {
    fn output_len(self, len: usize) -> usize {
        match self {
            Line::Sine => len,
            Line::Cosine => len + 2,
        }
    }
}

/// `kind` along every line (contiguous, length `len` = N - 1) of `data` into `out`, two lines
/// per complex FFT of length 2N: with u + i v extended oddly (Sine) the FFT is 2 S_v - 2i S_u,
/// extended evenly (Cosine) it is 2 C_u + 2i C_v.
fn transform_lines(kind: Line, data: &[f64], len: usize, out: &mut Vec<f64>, fft: &dyn Fft<f64>) {
    let n = len + 1;
    let lines = data.len() / len;
    let out_len = kind.output_len(len);
    out.clear();
    out.resize(lines * out_len, 0.0);
    let odd = if kind == Line::Sine { -1.0 } else { 1.0 };
    out.par_chunks_mut(2 * out_len)
        .zip(data.par_chunks(2 * len))
        .with_min_len(thread_share(lines.div_ceil(2)).min(64))
        .for_each_init(
            || {
                (
                    vec![Complex::new(0.0, 0.0); 2 * n],
                    vec![Complex::new(0.0, 0.0); fft.get_inplace_scratch_len()],
                )
            },
            |(buffer, scratch), (y, x)| {
                let (u, v) = x.split_at(len);
                buffer[0] = Complex::new(0.0, 0.0);
                buffer[n] = Complex::new(0.0, 0.0);
                for j in 1..n {
                    let c = Complex::new(u[j - 1], v.get(j - 1).copied().unwrap_or(0.0));
                    buffer[j] = c;
                    buffer[2 * n - j] = odd * c;
                }
                fft.process_with_scratch(buffer, scratch);
                let (yu, yv) = y.split_at_mut(out_len);
                match kind {
                    Line::Sine => {
                        for k in 1..n {
                            yu[k - 1] = -0.5 * buffer[k].im;
                            if let Some(v) = yv.get_mut(k - 1) {
                                *v = 0.5 * buffer[k].re;
                            }
                        }
                    }
                    Line::Cosine => {
                        for k in 0..=n {
                            yu[k] = 0.5 * buffer[k].re;
                            if let Some(v) = yv.get_mut(k) {
                                *v = 0.5 * buffer[k].im;
                            }
                        }
                    }
                }
            },
        );
}

/// `dst` = `src` with its axes rotated (axis 0 becomes the slowest): element (i0, rest) goes to
/// (rest, i0); in tiles of [`TILE`] x [`TILE`] (a transpose of d0 x m).
fn rotate_axes(src: &[f64], dst: &mut [f64], dims: &[usize]) {
    let d0 = dims[0];
    let m = src.len() / d0;
    dst.par_chunks_mut(TILE * m)
        .enumerate()
        .for_each(|(tile, out)| {
            let i0_start = tile * TILE;
            let rows = out.len() / m;
            for rest_start in (0..m).step_by(TILE) {
                let rest_end = (rest_start + TILE).min(m);
                for r in 0..rows {
                    let i0 = i0_start + r;
                    for rest in rest_start..rest_end {
                        out[r * m + rest] = src[rest * d0 + i0];
                    }
                }
            }
        });
}

/// Side of the tiles of [`rotate_axes`].
const TILE: usize = 16;

/// True on the steps where the force is recomputed (also when its store does not match the
/// particle count, e.g. on the first step).
/// System: the column's electrostatic forces, recomputed on every `every`-th step and held
/// ([`HeldForces`]). Runs every step in [`crate::StepSet::Electrostatics`].
pub fn coulomb_column(
    clock: Res<Clock>,
    mut state: ResMut<ColumnState>,
    particles: Res<Particles>,
    mut held: ResMut<HeldForces>,
) {
    let p = &*particles;
    let updated = due(clock.step, state.every, state.force.len(), p.len());
    if updated {
        state.update(p);
    }
    held.refresh("coulomb_column", updated, &state.force);
}

impl Renumber for ColumnState {
    /// The stored force moves; the short-range list is rebuilt on the next update.
    fn renumber(&mut self, perm: &Permutation) {
        perm.gather(&mut self.force);
        self.list.reference_position.clear();
    }
}
