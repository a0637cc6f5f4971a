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
//! ([`HeldForces`]) in between; within that, the mesh field is solved on every
//! `long_range_every`-th update only and held ([`ColumnLongRange`]). Every sum runs in a fixed order (assignment in particle order,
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

#[cfg(target_arch = "x86_64")]
mod avx2;

/// True when the CPU runs the AVX2 pair kernel ([`avx2::row`]).
fn has_avx2_fma() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    false
}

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
    /// The mesh (long-range) field is solved on every `long_range_every`-th update and held in
    /// between (`ColumnLongRange`), each particle's long-range force its current charge times
    /// the held field at it; the short range is summed on every update. The default 5 adds a
    /// force error of median 8e-4, 95th percentile 6e-3 to 7e-3 on the reference study's
    /// bubbling bed (every: 10 softened, a hold of 17 us; docs/electrostatics.md).
    #[param(unit = "updates", default = 5, min = 1)]
    pub long_range_every: u64,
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

/// The long-range (mesh) field of `coulomb_column` held between mesh solves: solved on every
/// `every`-th update of [`ColumnState`] (and whenever it does not match the particles), held in
/// between. Persisted in checkpoints under its own name (a checkpoint without it, from before
/// the long range could be held, resumes with a solve at its next update).
#[derive(Resource, Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ColumnLongRange {
    /// Mesh solves every `every` updates.
    pub every: u64,
    /// Updates so far (a solve when `updates % every == 0`).
    pub updates: u64,
    /// E_L at each particle at the last solve, by particle index \[V/m\].
    pub field: Vec<DVec3>,
    /// Induced charge of each mesh face from the mesh field at the last solve.
    pub face_charge: Vec<FaceCharge>,
}

impl ColumnLongRange {
    /// A long range solved on every `every`-th update.
    pub fn new(every: u64) -> Self {
        ColumnLongRange {
            every: every.max(1),
            ..Default::default()
        }
    }

    /// True when the next update solves the mesh.
    fn due(&self, n: usize) -> bool {
        self.field.len() != n || self.updates.is_multiple_of(self.every)
    }
}

impl Renumber for ColumnLongRange {
    /// The held field moves with its particles.
    fn renumber(&mut self, perm: &Permutation) {
        perm.gather(&mut self.field);
    }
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
    /// Short-range fraction of the Coulomb force against r^2 at the table's nodes, and its
    /// increment to the next node (see the module docs).
    table: Vec<[f64; 2]>,
    table_step: f64,
    /// Charge of the extended mesh (nodes -1..=N+1 per axis) of the last update.
    rho_ext: Vec<f64>,
    /// Field components on the extended mesh of the last update.
    field: Vec<Vec<f64>>,
    /// The reflections in the conducting walls of each wall mask (see [`reflections`]).
    images: Vec<Vec<Reflection>>,
    /// Work arrays of the updates, kept so that an update allocates nothing once the sizes
    /// have settled (a freed array of this size goes back to the system, and the next update
    /// would fault its pages in again): the folded charges and then the sine coefficients of
    /// the last solve, a field component's coefficients, the line transforms' output, the
    /// short range's slot records, wall masks, chunk windows and slot forces.
    coefficient: Vec<f64>,
    scaled: Vec<f64>,
    lines: Vec<f64>,
    record: Vec<[f64; 4]>,
    near: Vec<u8>,
    windows: Vec<Vec<DVec3>>,
    by_slot: Vec<DVec3>,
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

/// The nodes of a particle's cloud on the extended mesh (nodes -1..=N+1 per axis, axis 0
/// fastest): its first node and, per axis, the assignment's weights; the cloud's nodes are fixed
/// offsets from the first.
struct Stencil<'a> {
    mesh: &'a Mesh,
    scheme: Assignment,
    /// Extended nodes per axis (N + 3) and their strides.
    ext: Vec<usize>,
    ext_stride: Vec<usize>,
    /// The offsets of the cloud's nodes from its first node and, for each, which weight of each
    /// axis it takes.
    offsets: Vec<(usize, [usize; 3])>,
}

impl<'a> Stencil<'a> {
    fn new(mesh: &'a Mesh, scheme: Assignment) -> Self {
        let d = mesh.n.len();
        let ext: Vec<usize> = mesh.n.iter().map(|&n| n + 3).collect();
        let ext_stride: Vec<usize> = (0..d).map(|a| ext[..a].iter().product()).collect();
        let mut offsets = Vec::new();
        for_each_node(d, scheme.order() as usize, |o| {
            let offset: usize = (0..d).map(|a| o[a] * ext_stride[a]).sum();
            offsets.push((offset, o));
        });
        Stencil {
            mesh,
            scheme,
            ext,
            ext_stride,
            offsets,
        }
    }

    /// The extended-mesh index of the first node of the cloud at x and its weights per axis.
    #[inline]
    fn at(&self, x: DVec3) -> (usize, [[f64; 3]; 3]) {
        let (mut base, mut w) = (0usize, [[0.0; 3]; 3]);
        for (a, (wa, stride)) in w.iter_mut().zip(&self.ext_stride).enumerate() {
            let (first, weights) = self.scheme.weights(self.mesh.coordinate(x, a));
            base += (first + 1) as usize * stride;
            *wa = weights;
        }
        (base, w)
    }

    /// `scale` times the weight of the node `o` (per axis, which weight) of a cloud of weights
    /// `w` (the product taken from axis 0 on).
    #[inline]
    fn weight(&self, scale: f64, w: &[[f64; 3]; 3], o: [usize; 3]) -> f64 {
        let mut weight = scale * w[0][o[0]];
        for a in 1..self.ext.len() {
            weight *= w[a][o[a]];
        }
        weight
    }

    /// The values of up to three extended-mesh `grids` interpolated at x with the assignment's
    /// weights.
    #[inline]
    fn interpolate(&self, grids: &[Vec<f64>], x: DVec3) -> [f64; 3] {
        let (base, w) = self.at(x);
        let mut v = [0.0; 3];
        for &(offset, o) in &self.offsets {
            let weight = self.weight(1.0, &w, o);
            for (v, grid) in v.iter_mut().zip(grids) {
                *v += weight * grid[base + offset];
            }
        }
        v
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

/// The short-range pair law k_e q_a q_b f(r) / r^3 (times the separation), f from its table in
/// r^2 (linear interpolation), zero at r = 0 and beyond r_s.
struct PairLaw<'a> {
    table: &'a [[f64; 2]],
    /// 1 / the table's step in r^2 \[1/m^2\].
    inv_step: f64,
    rs2: f64,
    /// The rows run by the AVX2 kernel ([`avx2::row`], the same bits; where the CPU has AVX2
    /// and FMA), `planar` when every record has z = 0.
    avx2: bool,
    planar: bool,
}

impl PairLaw<'_> {
    /// k_e q q' f(r) / r^3 for 0 < r^2 < r_s^2, else 0 (no branch but the final select).
    #[inline(always)]
    fn coefficient(&self, qq: f64, r2: f64) -> f64 {
        let t = (r2 * self.inv_step).min(TABLE_INTERVALS as f64);
        let k = t as usize;
        let [value, slope] = self.table[k];
        let fraction = (t - k as f64).mul_add(slope, value);
        let s = COULOMB_CONSTANT * qq * fraction / (r2 * r2.sqrt());
        if r2 < self.rs2 && r2 > 0.0 { s } else { 0.0 }
    }

    /// The pairs of row a (slots `row`, records (x, y, z, q) in slot order): +F on each
    /// partner, -F on a, into the window that starts at slot `base`; every slot of `row` and
    /// `a` must index `record`, and `slot - base` the window (the list's rows and windows).
    #[inline(always)]
    fn row(&self, record: &[[f64; 4]], row: &[u32], a: usize, base: usize, window: &mut [DVec3]) {
        #[cfg(target_arch = "x86_64")]
        if self.avx2 {
            // SAFETY: AVX2 and FMA were detected ([`PairLaw::avx2`]); the slots as above.
            unsafe {
                if self.planar {
                    avx2::row::<true>(self, record, row, a, base, window)
                } else {
                    avx2::row::<false>(self, record, row, a, base, window)
                }
            }
            return;
        }
        self.portable_row(record, row, a, base, window)
    }

    /// [`PairLaw::row`] in portable code: the force on a summed in four partial sums (pair k
    /// into k mod 4) added in a fixed tree.
    #[inline(always)]
    fn portable_row(
        &self,
        record: &[[f64; 4]],
        row: &[u32],
        a: usize,
        base: usize,
        window: &mut [DVec3],
    ) {
        let ra = record[a];
        let mut acc = [[0.0f64; 4]; 3];
        for (k, &b) in row.iter().enumerate() {
            let rb = record[b as usize];
            let (dx, dy, dz) = (rb[0] - ra[0], rb[1] - ra[1], rb[2] - ra[2]);
            let r2 = dz.mul_add(dz, dy.mul_add(dy, dx * dx));
            let s = self.coefficient(ra[3] * rb[3], r2);
            let f = [s * dx, s * dy, s * dz];
            window[b as usize - base] += DVec3::from_array(f);
            for c in 0..3 {
                acc[c][k % 4] += f[c];
            }
        }
        let sum = |l: &[f64; 4]| (l[0] + l[1]) + (l[2] + l[3]);
        window[a - base] -= DVec3::new(sum(&acc[0]), sum(&acc[1]), sum(&acc[2]));
    }
}

/// The table of [`short_range_fraction`] over r^2 in [0, r_s^2]: at each of the
/// [`TABLE_INTERVALS`] + 1 nodes its value and the increment to the next (0 beyond r_s), and the
/// step in r^2 \[m^2\].
fn short_range_table(rs: f64, sigma: f64) -> (Vec<[f64; 2]>, f64) {
    let step = rs * rs / TABLE_INTERVALS as f64;
    let value = |k: usize| {
        if k <= TABLE_INTERVALS {
            short_range_fraction((k as f64 * step).sqrt(), sigma)
        } else {
            0.0
        }
    };
    let table = (0..=TABLE_INTERVALS)
        .map(|k| [value(k), value(k + 1) - value(k)])
        .collect();
    (table, step)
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
    /// positions and charges, the mesh solved on this update.
    pub fn update(&mut self, p: &Particles) {
        self.update_holding(p, &mut ColumnLongRange::new(1));
    }

    /// Recomputes [`ColumnState::force`], the wall reaction and the face charges at the current
    /// positions and charges, with the long-range field of `long` (solved now when due, else
    /// held): F_i = q_i E_L(x_i) + the short range.
    pub fn update_holding(&mut self, p: &Particles, long: &mut ColumnLongRange) {
        let n = p.len();
        self.force.clear();
        self.wall_reaction = DVec3::ZERO;
        if n > 0 {
            if long.due(n) {
                self.long_range(p, &mut long.field);
                long.face_charge.clone_from(&self.face_charge);
            } else {
                self.face_charge.clone_from(&long.face_charge);
            }
            long.updates += 1;
            self.force
                .extend(long.field.iter().zip(&p.charge).map(|(e, &q)| q * *e));
            self.book_short_range_induced_charge(p);
            self.short_range_forces(p);
            self.wall_reaction = -self.force.iter().copied().sum::<DVec3>();
        } else {
            self.face_charge.clear();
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
        let mut field = Vec::new();
        self.long_range(p, &mut field);
        field.iter().zip(&p.charge).map(|(e, &q)| q * *e).collect()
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

    /// The charges assigned to the mesh `mesh` (fitted to `p`), folded onto its unknowns and
    /// transformed: the sine coefficients of the long-range potential, c_k G(k) / W(k)^2 with
    /// the transforms' normalisation, into `coefficient`; returns the induced charge of every
    /// mesh face.
    ///
    /// Assignment and interpolation work on the extended mesh of the nodes -1..=N+1 per axis
    /// (one ghost node beyond each face, which the 3-node cloud of a particle on a face reaches),
    /// so that a particle's nodes are a fixed stencil of offsets from its first node
    /// ([`Stencil`]). The charge the ghosts and faces receive is then folded onto the unknowns
    /// as their odd images ([`fold_ghosts`]).
    fn solve_mesh(
        &mut self,
        p: &Particles,
        mesh: &Mesh,
        coefficient: &mut Vec<f64>,
    ) -> Vec<FaceCharge> {
        self.prepare_green(mesh);
        let stencil = Stencil::new(mesh, self.assignment);
        // Charge per extended node, in particle order.
        let rho_ext = &mut self.cache.rho_ext;
        rho_ext.clear();
        rho_ext.resize(stencil.ext.iter().product(), 0.0);
        for (x, &q) in p.position.iter().zip(&p.charge) {
            if q == 0.0 {
                continue;
            }
            let (base, w) = stencil.at(*x);
            for &(offset, o) in &stencil.offsets {
                rho_ext[base + offset] += stencil.weight(q, &w, o);
            }
        }
        fold_ghosts(rho_ext, &stencil.ext, &mesh.n, coefficient);
        let kinds = vec![Line::Sine; mesh.n.len()];
        self.transform(&mesh.inner(), &kinds, coefficient);
        let faces = self.face_charges(coefficient);
        for (c, g) in coefficient.iter_mut().zip(&self.cache.green) {
            *c *= g;
        }
        faces
    }

    /// The long-range field E_L(x_i) at every particle into `at_particles` \[V/m\], and the face
    /// charges. The field on the ghost nodes is set from its parity across the faces.
    fn long_range(&mut self, p: &Particles, at_particles: &mut Vec<DVec3>) {
        let mesh = Mesh::fit(&self.walls, p, self.spacing, self.margin);
        let mut coefficient = std::mem::take(&mut self.cache.coefficient);
        self.face_charge = self.solve_mesh(p, &mesh, &mut coefficient);
        let d = mesh.n.len();
        let inner = mesh.inner();
        // E_a = -sum_k c_k G(k) k_a cos(k_a x_a) prod_{b != a} sin(k_b x_b) at the nodes 0..=N of
        // axis a and 1..N-1 of the others, then on the extended nodes -1..=N+1 of every axis by
        // parity (E_a even across the faces normal to a, odd across the others).
        let mut field = std::mem::take(&mut self.cache.field);
        let mut scaled = std::mem::take(&mut self.cache.scaled);
        field.resize_with(d, Vec::new);
        for (a, field_a) in field.iter_mut().enumerate() {
            scaled.clear();
            scaled.extend(
                coefficient
                    .iter()
                    .zip(&self.cache.wave)
                    .map(|(c, k)| -c * k[a]),
            );
            let mut kinds = vec![Line::Sine; d];
            kinds[a] = Line::Cosine;
            self.transform(&inner, &kinds, &mut scaled);
            let dims: Vec<usize> = (0..d)
                .map(|b| if b == a { mesh.n[b] + 1 } else { inner[b] })
                .collect();
            extend_by_parity(&scaled, &dims, Some(a), &mesh.n, field_a);
        }
        self.cache.scaled = scaled;
        self.cache.coefficient = coefficient;
        // Interpolation with the assignment's weights.
        let stencil = Stencil::new(&mesh, self.assignment);
        let (field_ref, stencil) = (&field, &stencil);
        at_particles.clear();
        at_particles.resize(p.len(), DVec3::ZERO);
        at_particles
            .par_chunks_mut(CHUNK)
            .enumerate()
            .with_min_len(thread_share(p.len().div_ceil(CHUNK)))
            .for_each(|(c, out)| {
                for (k, f) in out.iter_mut().enumerate() {
                    *f = DVec3::from_array(
                        stencil.interpolate(field_ref, p.position[c * CHUNK + k]),
                    );
                }
            });
        self.cache.field = field;
        self.mesh = mesh.n;
    }

    /// Electrostatic energy of the charges in the grounded column at their current positions
    /// \[J\] (quasi-2D: of the charges in the plane, free space along z):
    ///
    ///   U = 1/2 sum_i q_i (phi_L(x_i) + phi_S(x_i)) - sum_i k_e q_i^2 alpha / sqrt(pi),
    ///
    /// phi_L the mesh potential of the Gaussian clouds and their images (phi_L = 0 on the
    /// walls), assigned and interpolated as for the forces; phi_S(x_i) = sum of k_e q erfc(alpha
    /// r) / r over the partners and the images (of the partners and of i itself) within r_s; the
    /// last term removes each cloud's potential at its own centre, k_e q 2 alpha / sqrt(pi). The
    /// grounded walls hold phi = 0, so ground does no work and U is the energy whose gradient
    /// the forces of [`ColumnState::update`] are, to the mesh's accuracy (the long-range force
    /// is differentiated spectrally, not from this interpolated potential). Leaves the state
    /// as it is but for its caches.
    pub fn potential_energy(&mut self, p: &Particles) -> f64 {
        if p.is_empty() {
            return 0.0;
        }
        let mesh = Mesh::fit(&self.walls, p, self.spacing, self.margin);
        let mut phi = Vec::new();
        self.solve_mesh(p, &mesh, &mut phi);
        let d = mesh.n.len();
        let inner = mesh.inner();
        self.transform(&inner, &vec![Line::Sine; d], &mut phi);
        let mut phi_ext = Vec::new();
        extend_by_parity(&phi, &inner, None, &mesh.n, &mut phi_ext);
        let stencil = Stencil::new(&mesh, self.assignment);
        let grids = [phi_ext];
        let alpha = 1.0 / (SQRT_2 * self.sigma);
        let long: f64 = p
            .position
            .iter()
            .zip(&p.charge)
            .map(|(x, &q)| {
                0.5 * q * stencil.interpolate(&grids, *x)[0]
                    - COULOMB_CONSTANT * q * q * alpha / PI.sqrt()
            })
            .sum();
        long + self.short_range_energy(p)
    }

    /// The transform of `data` (dims `inner`: the unknowns 1..N-1 per axis, axis 0 fastest)
    /// with the line transform `kinds[a]` along axis a (see [`Line`]), unnormalised, in place.
    fn transform(&mut self, inner: &[usize], kinds: &[Line], data: &mut Vec<f64>) {
        let mut dims = inner.to_vec();
        let mut lines_out = std::mem::take(&mut self.cache.lines);
        for &kind in kinds {
            let fft = self.fft(2 * (dims[0] + 1));
            transform_lines(kind, data, dims[0], &mut lines_out, &*fft);
            dims[0] = kind.output_len(dims[0]);
            data.resize(lines_out.len(), 0.0);
            rotate_axes(&lines_out, data, &dims);
            dims.rotate_left(1);
        }
        self.cache.lines = lines_out;
    }

    /// The short-range table and the wall reflections (built once), and the short-range list
    /// valid for the current positions (rebuilt when a particle moved half the skin).
    fn prepare_short_range(&mut self, p: &Particles) {
        let rs = self.short_range;
        if self.cache.table.is_empty() {
            (self.cache.table, self.cache.table_step) = short_range_table(rs, self.sigma);
            let walls = &self.walls;
            self.cache.images = (0..64u8)
                .map(|m| {
                    let mut v = Vec::new();
                    reflections(walls, m, |r| v.push(r));
                    v
                })
                .collect();
        }
        let n = p.len();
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
    }

    /// Position and charge (x, y, z, q) in the list's slot order into `record`, and the
    /// conducting walls within r_s of each slot (bit 2a: lo wall of axis a, 2a + 1: hi) into
    /// `near`.
    fn slot_records(&self, p: &Particles, record: &mut Vec<[f64; 4]>, near: &mut Vec<u8>) {
        let rs = self.short_range;
        record.clear();
        record.extend(self.list.order.iter().map(|&i| {
            let x = p.position[i as usize];
            [x.x, x.y, x.z, p.charge[i as usize]]
        }));
        near.clear();
        near.extend(record.iter().map(|r| {
            let mut m = 0u8;
            for (a, w) in self.walls.axes.iter().enumerate() {
                if w.lo.is_some_and(|c| r[a] - c < rs) {
                    m |= 1 << (2 * a);
                }
                if w.hi.is_some_and(|c| c - r[a] < rs) {
                    m |= 1 << (2 * a + 1);
                }
            }
            m
        }));
    }

    /// The short-range energy 1/2 sum_i q_i phi_S(x_i) \[J\] (see
    /// [`ColumnState::potential_energy`]): each listed pair within r_s once, k_e q_a q_b
    /// erfc(alpha r) / r; a pair and the images of its partner within r_s once (the image of b
    /// seen by a and that of a seen by b are the same distance apart), with the image's sign;
    /// a particle and its own images half.
    fn short_range_energy(&mut self, p: &Particles) -> f64 {
        self.prepare_short_range(p);
        let (mut record, mut near) = (Vec::new(), Vec::new());
        self.slot_records(p, &mut record, &mut near);
        let (rs2, alpha) = (
            self.short_range * self.short_range,
            1.0 / (SQRT_2 * self.sigma),
        );
        let law = |qq: f64, d: DVec3| {
            let r2 = d.length_squared();
            if r2 > 0.0 && r2 < rs2 {
                let r = r2.sqrt();
                COULOMB_CONSTANT * qq * libm::erfc(alpha * r) / r
            } else {
                0.0
            }
        };
        let list = &self.list;
        let images = &self.cache.images;
        let mut energy = 0.0;
        for a in 0..record.len() {
            let (xa, qa) = (DVec3::from_slice(&record[a][..3]), record[a][3]);
            let partners =
                &list.partner[list.row_start[a] as usize..list.row_start[a + 1] as usize];
            for &b in partners {
                let b = b as usize;
                let (xb, qb) = (DVec3::from_slice(&record[b][..3]), record[b][3]);
                energy += law(qa * qb, xa - xb);
                for r in &images[(near[a] & near[b]) as usize] {
                    energy += law(r.sign * qa * qb, xa - r.apply(xb));
                }
            }
            for r in &images[near[a] as usize] {
                energy += 0.5 * law(r.sign * qa * qa, xa - r.apply(xa));
            }
        }
        energy
    }

    /// Adds the short-range pair and image forces.
    fn short_range_forces(&mut self, p: &Particles) {
        let n = p.len();
        self.prepare_short_range(p);
        let mut record = std::mem::take(&mut self.cache.record);
        let mut near = std::mem::take(&mut self.cache.near);
        self.slot_records(p, &mut record, &mut near);
        let rs = self.short_range;
        let list = &self.list;
        let images = &self.cache.images;
        let pair = PairLaw {
            table: &self.cache.table,
            inv_step: 1.0 / self.cache.table_step,
            rs2: rs * rs,
            avx2: has_avx2_fma(),
            planar: self.walls.planar,
        };
        let chunks = list.chunk_start.len().saturating_sub(1);
        let mut windows = std::mem::take(&mut self.cache.windows);
        windows.resize_with(chunks, Vec::new);
        windows
            .par_iter_mut()
            .enumerate()
            .with_min_len(thread_share(chunks))
            .for_each(|(c, window)| {
                let start = list.chunk_start[c] as usize;
                let end = list.chunk_start[c + 1] as usize;
                window.clear();
                window.resize(list.window_end[c] as usize - start, DVec3::ZERO);
                for a in start..end {
                    if record[a][3] == 0.0 {
                        continue;
                    }
                    let partners =
                        &list.partner[list.row_start[a] as usize..list.row_start[a + 1] as usize];
                    pair.row(&record, partners, a, start, window);
                    if near[a] != 0 {
                        let xi = DVec3::from_slice(&record[a][..3]);
                        let qi = record[a][3];
                        let mut on_a = DVec3::ZERO;
                        for &b in partners {
                            let b = b as usize;
                            let common = near[a] & near[b];
                            if common == 0 {
                                continue;
                            }
                            let (xj, qj) = (DVec3::from_slice(&record[b][..3]), record[b][3]);
                            for r in &images[common as usize] {
                                let d = xi - r.apply(xj);
                                let fi = pair.coefficient(r.sign * qi * qj, d.length_squared()) * d;
                                on_a += fi;
                                window[b - start] -= r.flip * fi;
                            }
                        }
                        for r in &images[near[a] as usize] {
                            let d = xi - r.apply(xi);
                            on_a += pair.coefficient(r.sign * qi * qi, d.length_squared()) * d;
                        }
                        window[a - start] += on_a;
                    }
                }
            });
        let mut by_slot = std::mem::take(&mut self.cache.by_slot);
        by_slot.clear();
        by_slot.resize(n, DVec3::ZERO);
        for (c, window) in windows.iter().enumerate() {
            let start = list.chunk_start[c] as usize;
            for (s, f) in by_slot[start..start + window.len()].iter_mut().zip(window) {
                *s += *f;
            }
        }
        for (&i, f) in list.order.iter().zip(&by_slot) {
            self.force[i as usize] += *f;
        }
        self.cache.record = record;
        self.cache.near = near;
        self.cache.windows = windows;
        self.cache.by_slot = by_slot;
    }
}

/// The charge of the extended mesh (nodes -1..=N+1 per axis, dims `ext`) folded onto the
/// unknowns 1..N-1: a ghost node -1 or N+1 holds the odd image of node 1 or N-1 (phi = 0 on the
/// faces), the faces 0 and N hold none. Line by line along axis 0, each output line the signed
/// sum of the source lines its node takes along the other axes, in a fixed order; into `out`.
fn fold_ghosts(rho_ext: &[f64], ext: &[usize], n: &[usize], out: &mut Vec<f64>) {
    let d = n.len();
    let inner: Vec<usize> = n.iter().map(|&n| n - 1).collect();
    // The (extended node, sign) terms of unknown j (1..N-1) along an axis of N intervals.
    let terms = |j: usize, n: usize| {
        let mut t = vec![(j + 1, 1.0)];
        if j == 1 {
            t.push((0, -1.0));
        }
        if j == n - 1 {
            t.push((n + 2, -1.0));
        }
        t
    };
    let per_axis: Vec<Vec<Vec<(usize, f64)>>> = (1..d)
        .map(|a| (1..n[a]).map(|j| terms(j, n[a])).collect())
        .collect();
    let (n0, e0) = (n[0], ext[0]);
    let lines: usize = inner[1..].iter().product();
    out.clear();
    out.resize(inner[0] * lines, 0.0);
    for (line, row) in out.chunks_mut(inner[0]).enumerate() {
        // The source lines: products of the terms of the other axes.
        let mut sources = vec![(0usize, 1.0)];
        let (mut rest, mut stride) = (line, e0);
        for (a, axis_terms) in per_axis.iter().enumerate() {
            let j = rest % inner[a + 1];
            rest /= inner[a + 1];
            sources = sources
                .iter()
                .flat_map(|&(o, s)| {
                    axis_terms[j]
                        .iter()
                        .map(move |&(k, t)| (o + k * stride, s * t))
                })
                .collect();
            stride *= ext[a + 1];
        }
        for (offset, sign) in sources {
            let src = &rho_ext[offset..offset + e0];
            for (r, v) in row.iter_mut().zip(&src[2..n0 + 1]) {
                *r += sign * v;
            }
            row[0] -= sign * src[0];
            row[n0 - 2] -= sign * src[n0 + 2];
        }
    }
}

/// A mesh function on the extended mesh (nodes -1..=N+1 per axis) into `out`, from its values
/// `e` (dims `dims`: nodes 0..=N along the axis `even`, 1..N-1 along the others): even across
/// the faces normal to `even` (field component E_even), odd (zero on the faces) across the
/// others; `even: None`, odd across every face (the potential).
fn extend_by_parity(
    e: &[f64],
    dims: &[usize],
    even: Option<usize>,
    n: &[usize],
    out: &mut Vec<f64>,
) {
    let d = n.len();
    // Extended node (0..N+3) -> (source index, sign) along axis a, None where the value is 0.
    let source = |a: usize, ext: usize| -> Option<(usize, f64)> {
        let node = ext as i64 - 1;
        let n = n[a] as i64;
        if Some(a) == even {
            Some((node.abs().min(2 * n - node) as usize, 1.0))
        } else if node == 0 || node == n {
            None
        } else if node < 0 {
            Some((0, -1.0))
        } else if node > n {
            Some((n as usize - 2, -1.0))
        } else {
            Some((node as usize - 1, 1.0))
        }
    };
    let ext: Vec<usize> = n.iter().map(|&n| n + 3).collect();
    let (n0, e0) = (n[0], ext[0]);
    out.clear();
    out.resize(ext.iter().product(), 0.0);
    for (line, row) in out.chunks_mut(e0).enumerate() {
        let (mut rest, mut offset, mut sign, mut stride) = (line, 0usize, 1.0, dims[0]);
        for a in 1..d {
            let j = rest % ext[a];
            rest /= ext[a];
            match source(a, j) {
                Some((k, s)) => {
                    offset += k * stride;
                    sign *= s;
                }
                None => {
                    sign = 0.0;
                    break;
                }
            }
            stride *= dims[a];
        }
        if sign == 0.0 {
            continue;
        }
        let src = &e[offset..offset + dims[0]];
        if even == Some(0) {
            for (r, v) in row[1..n0 + 2].iter_mut().zip(src) {
                *r = sign * v;
            }
            row[0] = sign * src[1];
            row[n0 + 2] = sign * src[n0 - 1];
        } else {
            for (r, v) in row[2..n0 + 1].iter_mut().zip(src) {
                *r = sign * v;
            }
            row[0] = -sign * src[0];
            row[n0 + 2] = -sign * src[n0 - 2];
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
    mut long: ResMut<ColumnLongRange>,
    particles: Res<Particles>,
    mut held: ResMut<HeldForces>,
) {
    let p = &*particles;
    let updated = due(clock.step, state.every, state.force.len(), p.len());
    if updated {
        state.update_holding(p, &mut long);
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The AVX2 rows give the bits of the portable rows: random records (charges of both signs,
    /// distances from 0, a coincident pair, to beyond r_s), rows of every length 0..=9 (the
    /// tails of a group), planar and not.
    #[test]
    fn avx2_rows_are_the_portable_bits() {
        if !has_avx2_fma() {
            return;
        }
        let (rs, sigma) = (3e-4, 3e-4 / (SQRT_2 * 3.0));
        let (table, step) = short_range_table(rs, sigma);
        let mut state = 7u64;
        let mut uniform = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        for planar in [true, false] {
            let n = 64;
            let mut record: Vec<[f64; 4]> = (0..n)
                .map(|_| {
                    let z = if planar { 0.0 } else { 4e-4 * uniform() };
                    [
                        4e-4 * uniform(),
                        4e-4 * uniform(),
                        z,
                        1e-12 * (uniform() - 0.5),
                    ]
                })
                .collect();
            record[5] = record[4];
            for a in 0..n - 10 {
                let len = a % 10;
                let row: Vec<u32> = (a + 1..a + 1 + len).map(|b| b as u32).collect();
                let run = |avx2: bool| {
                    let law = PairLaw {
                        table: &table,
                        inv_step: 1.0 / step,
                        rs2: rs * rs,
                        avx2,
                        planar,
                    };
                    let mut window = vec![DVec3::ZERO; n];
                    law.row(&record, &row, a, 0, &mut window);
                    window
                };
                let (fast, portable) = (run(true), run(false));
                for (f, p) in fast.iter().zip(&portable) {
                    assert_eq!(
                        f.to_array().map(f64::to_bits),
                        p.to_array().map(f64::to_bits)
                    );
                }
            }
        }
    }
}
