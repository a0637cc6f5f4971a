//! The contact pass over the neighbour list: pairs in blocks of [`BLOCK`], each first measured
//! as a whole ([`BlockGeometry`]) and sorted into bit masks ([`BlockMasks`]), then the forces of
//! the touching pairs and the bookings of the pairs just apart; pass 1 per chunk of rows in
//! parallel, pass 2 ([`add_pending_reactions`]) gathering the forces of the pairs that cross a
//! chunk boundary in a fixed order.

use crate::neighbour::{NeighbourList, PairForce, PairHistory, row_pairs};
use crate::parallel::{clear_for, split_at_bounds, thread_share};
use crate::state::*;
use bevy_ecs::prelude::*;
use glam::{DVec2, DVec3};
use rayon::prelude::*;
use std::collections::HashMap;
use std::ops::Range;

use super::law::{ContactConstants, ContactModel, ContactSpace, Overlap, hertz_mindlin_force};
use super::walls::{WallContactHistory, WallPair};

/// The force-law constants and the two members of every listed pair, in list order: derived
/// state, recomputed at each neighbour-list build (R* and m* of the pair, coefficients of its
/// species pair). Each distinct set of constants is kept once, in `kinds`, and a pair holds the
/// index of its set: a bed of a few species and radii has a few sets, so the pass streams 4
/// bytes per pair instead of 40 (docs/PERFORMANCE.md, "The 3D contact pass: pair constants by
/// kind, touching pairs by mask"). The members are a checked copy of the list's: at every
/// update, each pair (i, j) is checked to have i < j < `particles` (the first members ascend by
/// construction: the rows are walked in order), which is what lets the contact kernel index the
/// particle arrays without bounds checks (see `contact_rows`).
#[derive(Resource, Clone, Debug, Default)]
pub struct PairConstants {
    /// The distinct constants of the listed pairs, in order of first appearance.
    kinds: Vec<ContactConstants>,
    /// The index into `kinds` of each listed pair's constants.
    kind: Vec<u32>,
    /// The first member i of each listed pair.
    first: Vec<u32>,
    /// The second member j of each listed pair.
    second: Vec<u32>,
    /// The particle count the members were checked against.
    particles: usize,
    /// The list build they belong to (`NeighbourList::builds`; 0: none yet).
    build: u64,
    /// Per block of the contact pass (chunk by chunk, [`BLOCK`] pairs each from the chunk's
    /// first pair), bit b: pair b of the block may be touching. A superset of the pairs whose
    /// history holds a collision (`max_area > 0`), set from the histories when the list is
    /// built and then to the block's touching pairs by each pass: a pair apart whose bit is
    /// clear has nothing to book, so the pass skips it.
    may_touch: Vec<u64>,
    /// Whether `may_touch` is laid out for the current list (cleared by each update).
    may_touch_laid_out: bool,
}

impl PairConstants {
    fn update(&mut self, model: &ContactModel, list: &NeighbourList, p: &Particles) {
        let ns = model.species_count;
        let n = p.len();
        let pairs = list.partner.len();
        self.kinds.clear();
        let mut index: HashMap<[u64; 5], u32> = HashMap::new();
        clear_for(&mut self.kind, pairs);
        clear_for(&mut self.first, pairs);
        clear_for(&mut self.second, pairs);
        for (i, k) in row_pairs(&list.row_start) {
            let j = list.partner[k] as usize;
            assert!(
                i < j && j < n,
                "neighbour list pair ({i}, {j}) out of order for {n} particles"
            );
            let (ri, rj, mi, mj) = (p.radius[i], p.radius[j], p.mass[i], p.mass[j]);
            let k = ContactConstants::new(
                &model.pair[p.species[i] as usize * ns + p.species[j] as usize],
                ri * rj / (ri + rj),
                mi * mj / (mi + mj),
            );
            // Neighbouring pairs mostly share the constants: the last pair's kind first.
            let kind = match self.kind.last() {
                Some(&last) if self.kinds[last as usize].bits() == k.bits() => last,
                _ => {
                    let kinds = &mut self.kinds;
                    *index.entry(k.bits()).or_insert_with(|| {
                        kinds.push(k);
                        (kinds.len() - 1) as u32
                    })
                }
            };
            self.kind.push(kind);
            self.first.push(i as u32);
            self.second.push(j as u32);
        }
        self.particles = n;
        self.build = list.builds;
        self.may_touch_laid_out = false;
    }

    /// Lays `may_touch` out for the contact-pass chunks whose pairs start at `pair_bounds`
    /// (blocks from `block_bounds`), from the histories `history`, unless it already is (the
    /// chunks are a function of the particle count, which an update follows).
    fn lay_out_may_touch(
        &mut self,
        pair_bounds: &[usize],
        block_bounds: &[usize],
        history: &[PairHistory],
    ) {
        if self.may_touch_laid_out {
            return;
        }
        self.may_touch.clear();
        self.may_touch.resize(*block_bounds.last().unwrap_or(&0), 0);
        for (c, pairs) in pair_bounds.windows(2).enumerate() {
            for k in pairs[0]..pairs[1] {
                let (block, b) = ((k - pairs[0]) / BLOCK, (k - pairs[0]) % BLOCK);
                self.may_touch[block_bounds[c] + block] |=
                    u64::from(history[k].max_area > 0.0) << b;
            }
        }
        self.may_touch_laid_out = true;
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

/// The arguments of [`contact_forces`]: what the `hertz_mindlin` system hands the pass.
pub(super) type ContactArgs<'a> = (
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
    kinds: &'a [ContactConstants],
    kind: &'a [u32],
    record_ends: bool,
    record_gains: bool,
}

/// The outputs of a chunk of rows: its slices of the pair arrays (from the chunk's first pair)
/// and of the particle arrays (from its first particle).
struct RowOutputs<'a> {
    base: usize,
    history: &'a mut [PairHistory],
    /// The chunk's blocks' `may_touch` masks (see [`PairConstants`]).
    may_touch: &'a mut [u64],
    pair_force: &'a mut [PairForce],
    force: &'a mut [DVec3],
    torque: &'a mut [DVec3],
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

/// One touching pair of a [`BlockGeometry`].
struct PairGeometry<V> {
    d: V,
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
    /// The geometry of pair `b` of the last [`BlockGeometry::measure`].
    ///
    /// # Safety
    /// `b < BLOCK`.
    #[inline(always)]
    unsafe fn pair(&self, b: usize) -> PairGeometry<V> {
        unsafe {
            PairGeometry {
                d: *self.d.get_unchecked(b),
                inv_dist: *self.inv_dist.get_unchecked(b),
                overlap: Overlap {
                    delta: *self.delta.get_unchecked(b),
                    sqrt: *self.sqrt_delta.get_unchecked(b),
                    fourth_root: *self.fourth_root_delta.get_unchecked(b),
                },
            }
        }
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

/// The pairs of a block as bit masks (bit b for pair b): those that touch, and those whose
/// second member lies beyond the chunk (cross-chunk pairs, whose forces wait for pass 2).
/// Whether a listed pair touches is close to a coin toss (0.38 of the 3D slab's listed pairs
/// are apart): a branch on it mispredicted 1.7 times per particle-step there, so the pass walks
/// the set bits of each mask instead (docs/PERFORMANCE.md, "The 3D contact pass: pair constants
/// by kind, touching pairs by mask"). The forces still reach each particle in list order: the
/// same sums bit for bit.
#[derive(Clone, Copy)]
struct BlockMasks {
    touching: u64,
    /// The pairs apart with something to book: a collision that may have ended (the bit of
    /// [`PairConstants`]' `may_touch`), or a cross-chunk pair, whose slot gets no force.
    apart_to_book: u64,
    cross: u64,
}

impl BlockMasks {
    /// The masks of the last [`BlockGeometry::measure`] of `second.len()` pairs, for a chunk
    /// that ends before particle `chunk_end`, with `may_touch` the block's pairs that may have
    /// been touching. A pair touches unless |d|^2 >= (R_i + R_j)^2.
    #[inline(always)]
    fn of<V: ContactSpace>(
        g: &BlockGeometry<V>,
        second: &[u32],
        chunk_end: usize,
        may_touch: u64,
    ) -> Self {
        let (mut touching, mut cross) = (0u64, 0u64);
        let pairs = g.dist2.iter().zip(&g.rsum).zip(second);
        for (b, ((&dist2, &rsum), &j)) in pairs.enumerate() {
            touching |= u64::from(!(dist2 >= rsum * rsum)) << b;
            cross |= u64::from(j as usize >= chunk_end) << b;
        }
        let all = u64::MAX >> (BLOCK - second.len());
        BlockMasks {
            touching,
            apart_to_book: all & !touching & (may_touch | cross),
            cross,
        }
    }

    /// The slot of cross-chunk pair `b` among the block's cross-chunk pairs.
    #[inline(always)]
    fn cross_slot(&self, b: usize) -> usize {
        (self.cross & ((1u64 << b) - 1)).count_ones() as usize
    }
}

/// The indices of the set bits of `mask`, ascending.
#[inline(always)]
fn set_bits(mut mask: u64) -> impl Iterator<Item = usize> {
    std::iter::from_fn(move || {
        (mask != 0).then(|| {
            let b = mask.trailing_zeros() as usize;
            mask &= mask - 1;
            b
        })
    })
}

/// Pass 1 of [`hertz_mindlin`] on the listed pairs `pairs` (those whose first member is in the
/// chunk), in list order, then its wall contacts among `near` (the chunk's candidate pairs).
/// Each pair force goes straight to the force and torque of i, and so does minus it (same arm)
/// to j when j is in the chunk; for j beyond it, the force waits in the pair's slot for pass 2.
/// One flat loop over the chunk's pairs, not one per row: rows are short (about 2.4 pairs on
/// the reference bed) and of varying length, so a loop per row mispredicts its exit. The loop
/// runs in blocks of [`BLOCK`] pairs, each first measured as a whole ([`BlockGeometry`]), then
/// sorted ([`BlockMasks`]): the pairs apart that just separated or cross the chunk are booked,
/// then the touching pairs get their forces, each in list order.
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
    near: &mut [WallPair],
) {
    let p = inp.p.same_length();
    let ratio = inp.model.tangential_damping_ratio;
    let chunk_end = out.base + out.force.len();
    let force = &mut *out.force;
    let torque = &mut out.torque[..force.len()];
    // SAFETY (every `get_unchecked*` below): the indices are in bounds, see the doc comment.
    let (velocity, angular_velocity, radius) = (p.velocity, p.angular_velocity, p.radius);
    let mut geometry = BlockGeometry::<V>::default();
    // The chunk's cross-chunk pairs (j beyond the chunk), in list order; `cross` the slots of the
    // blocks not yet walked.
    let mut cross = &mut out.pair_force[..];
    let blocks = inp.first[pairs.clone()]
        .chunks(BLOCK)
        .zip(inp.second[pairs.clone()].chunks(BLOCK))
        .zip(out.history.chunks_mut(BLOCK))
        .zip(inp.kind[pairs].chunks(BLOCK))
        .zip(out.may_touch.iter_mut());
    for ((((first, second), history), kind), may_touch) in blocks {
        geometry.measure(&p, first, second);
        let masks = BlockMasks::of(&geometry, second, chunk_end, *may_touch);
        *may_touch = masks.touching;
        let (block_cross, rest) =
            std::mem::take(&mut cross).split_at_mut(masks.cross.count_ones() as usize);
        cross = rest;
        for b in set_bits(masks.apart_to_book) {
            let h = &mut history[b];
            let j = second[b];
            out.tally
                .separate(h, first[b] as usize, Partner::Particle(j), inp.record_ends);
            if j as usize >= chunk_end {
                block_cross[masks.cross_slot(b)] = PairForce::default();
            }
        }
        for b in set_bits(masks.touching) {
            // SAFETY: b indexes the block (`BlockMasks::of`), and every kind indexes `kinds`
            // (`PairConstants::update`).
            let (i, j, g, h, k) = unsafe {
                (
                    *first.get_unchecked(b) as usize,
                    *second.get_unchecked(b) as usize,
                    geometry.pair(b),
                    history.get_unchecked_mut(b),
                    inp.kinds.get_unchecked(*kind.get_unchecked(b) as usize),
                )
            };
            debug_assert!(out.base <= i && i < j && j < p.position.len() && i < chunk_end);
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
                block_cross[masks.cross_slot(b)] = PairForce {
                    force: res.force.to_space(),
                    arm: V::spin_to_space(res.arm),
                };
            }
        }
    }
    assert!(
        cross.is_empty(),
        "cross-chunk pairs out of step with the list"
    );
    for pair in near {
        let (i, w, k, h) = (
            pair.i as usize,
            pair.wall as usize,
            &pair.constants,
            &mut pair.history,
        );
        let wall = &inp.walls[w];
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
pub(super) fn contact_forces<V: ContactSpace>(
    (model, dt, walls, list, wall_history, p, events, stats, constants): ContactArgs,
) {
    let n = p.len();
    let nw = walls.walls.len();
    if !wall_history.is_for(n, nw) {
        *wall_history = WallContactHistory::new(n, nw);
    }
    if wall_history.near_build != list.builds {
        wall_history.update_near(model, list, p, &walls.walls);
    }
    if constants.build != list.builds || constants.particles != n {
        constants.update(model, list, p);
    }
    events.ended.clear();
    events.area_gains.clear();

    // Pass 1, rows in fixed chunks of `ContactSpace::contact_chunk` particles (see
    // `contact_rows`): chunk c holds the pairs whose first member is in its particle range.
    assert_eq!(
        list.history.len(),
        constants.first.len(),
        "pair histories out of step with the list"
    );
    let chunk = V::contact_chunk(n);
    list.use_contact_chunk(chunk);
    let particle_bounds: Vec<usize> = (0..n).step_by(chunk).chain([n]).collect();
    let pair_bounds: Vec<usize> = particle_bounds
        .iter()
        .map(|&b| constants.first.partition_point(|&i| (i as usize) < b))
        .collect();
    let block_bounds: Vec<usize> = std::iter::once(0)
        .chain(pair_bounds.windows(2).scan(0, |blocks, pairs| {
            *blocks += (pairs[1] - pairs[0]).div_ceil(BLOCK);
            Some(*blocks)
        }))
        .collect();
    constants.lay_out_may_touch(&pair_bounds, &block_bounds, &list.history);
    let near = &mut wall_history.near;
    let near_bounds: Vec<usize> = particle_bounds
        .iter()
        .map(|&b| near.partition_point(|e| (e.i as usize) < b))
        .collect();
    let (bodies, force, torque) = Bodies::split(p);
    let PairConstants {
        first,
        second,
        kinds,
        kind,
        may_touch,
        ..
    } = &mut *constants;
    let inp = RowInputs {
        model,
        dt,
        walls: &walls.walls,
        p: bodies,
        first,
        second,
        kinds,
        kind,
        record_ends: events.record_ends,
        record_gains: events.record_area_gains,
    };
    let tallies: Vec<ChunkTally> = split_at_bounds(&mut list.history, &pair_bounds)
        .into_iter()
        .zip(split_at_bounds(&mut list.pair_force, &list.cross_bounds))
        .zip(split_at_bounds(&mut *force, &particle_bounds))
        .zip(split_at_bounds(&mut *torque, &particle_bounds))
        .zip(split_at_bounds(near, &near_bounds))
        .zip(split_at_bounds(may_touch, &block_bounds))
        .zip(particle_bounds.windows(2))
        .zip(pair_bounds.windows(2))
        .collect::<Vec<_>>()
        .into_par_iter()
        .with_min_len(thread_share(particle_bounds.len() - 1))
        .map(
            |(((((((history, pair_force), force), torque), near), may_touch), rows), pairs)| {
                let mut out = RowOutputs {
                    base: rows[0],
                    history,
                    may_touch,
                    pair_force,
                    force,
                    torque,
                    tally: ChunkTally::default(),
                };
                contact_rows::<V>(&inp, &mut out, pairs[0]..pairs[1], near);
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
        for &c in &list.column_pair[column_start[e] as usize..column_start[e + 1] as usize] {
            let pf = &list.pair_force[c as usize];
            f += V::from_space(pf.force);
            arm += V::spin_from_space(pf.arm);
        }
        (-f).add_to_space(&mut force[j - start]);
        V::spin_add_to_space(arm * radius[j], &mut torque[j - start]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::contact::HertzMindlinParams;

    /// Pair constants by kind: on a row of spheres 1 um apart, of two species (different
    /// stiffness) and two radii, each listed pair's kind holds, bit for bit, the constants of
    /// its own pair, and pairs alike share one kind: species a-a, a-b (= b-a), b-b and a-a with
    /// radii 50 and 80 um are the row's four kinds among its six pairs.
    #[test]
    fn each_pair_gets_the_constants_of_its_own_kind() {
        let material = |name: &str, youngs_modulus: f64| Material {
            name: name.into(),
            youngs_modulus,
            poisson_ratio: 0.3,
            density: 1500.0,
            friction: 0.3,
            work_function: 5.0,
        };
        let species = SpeciesTable {
            species: ["a", "b"]
                .iter()
                .zip([1e9, 3e9])
                .map(|(&name, e)| Species {
                    name: name.into(),
                    material: material(name, e),
                    radius: 5e-5,
                })
                .collect(),
        };
        let row = [
            (0, 5e-5),
            (0, 5e-5),
            (0, 5e-5),
            (1, 5e-5),
            (1, 5e-5),
            (0, 5e-5),
            (0, 8e-5),
        ];
        let mut p = Particles::default();
        let mut x = 0.0;
        for (id, &(s, r)) in row.iter().enumerate() {
            x += r;
            p.push(
                id as u64,
                s,
                &species.species[s as usize],
                r,
                DVec3::new(x, 0.0, 0.0),
            );
            x += r + 1e-6;
        }
        let params = HertzMindlinParams {
            restitution: Some(0.9),
            tangential_damping_ratio: 1.0,
        };
        let model = ContactModel::new(&params, &species, &Walls::default());
        let mut list = NeighbourList::new(1e-5);
        list.rebuild(&p);
        let mut constants = PairConstants::default();
        constants.update(&model, &list, &p);
        assert_eq!(constants.first, [0, 1, 2, 3, 4, 5], "neighbours only");
        for (k, (&i, &j)) in constants.first.iter().zip(&constants.second).enumerate() {
            let (i, j) = (i as usize, j as usize);
            let (ri, rj, mi, mj) = (p.radius[i], p.radius[j], p.mass[i], p.mass[j]);
            let own = ContactConstants::new(
                &model.pair[p.species[i] as usize * 2 + p.species[j] as usize],
                ri * rj / (ri + rj),
                mi * mj / (mi + mj),
            );
            assert_eq!(
                constants.kinds[constants.kind[k] as usize].bits(),
                own.bits()
            );
        }
        assert_eq!(constants.kind, [0, 0, 1, 2, 1, 3]);
        assert_eq!(constants.kinds.len(), 4);
    }
}
