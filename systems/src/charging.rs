//! `condenser_charging`: contact electrification by the condenser model (docs/physics.md section 3).
//!
//! Over a contact between bodies i and j the charge moved from i to j is
//!
//! ```text
//! dq = k_s dS dV,        q_i -= dq,  q_j += dq                      [C]
//! dV = (phi_i - phi_j) - V'                                          [V]
//! particle-particle:         V' = (z_pp / eps0) (q_j/A_j - q_i/A_i)
//! particle-conducting wall:  V' = -(xi z_pw / eps0) q_i/A_i
//! ```
//!
//! with A = 4 pi R^2 the particle's surface area, k_s [C m^-2 V^-1] the transfer coefficient,
//! z_pp, z_pw \[m\] the cut-off gaps and xi [-] the wall factor. The higher work function charges
//! negative, and V' is signed so that the induced potential opposes further transfer.
//!
//! Timings ([`ChargingTiming`]):
//! - `per_collision` (default): once per collision, when the contact ends, with dS = S_m (the
//!   largest contact area of that collision, [`ContactEvents::ended`]) and dV at separation;
//! - `incremental`: on every increase of the largest contact area of an ongoing contact, with
//!   dS = S(t) - S_max so far ([`ContactEvents::area_gains`]); nothing on unloading.
//!
//! Events are applied one after the other in the order of the event list (which the contact
//! system writes in a fixed order), each with the charges left by the previous one, so a run is
//! deterministic and bit-identical on any thread count.
//!
//! Walls: charge moved into a conducting (grounded) wall is booked in
//! [`ChargeLedger::to_ground`]. **Non-conducting walls exchange no charge** (documented choice):
//! the condenser model of docs/physics.md is written for a grounded conductor, and an insulating wall
//! would need its own surface-charge state, which the walls do not carry.
//!
//! Optional extensions (off by default):
//! - air-breakdown cap |q|/A <= sigma_max (2.7e-5 C/m^2): applied to both bodies after each
//!   transfer, the excess booked in [`ChargeLedger::dissipated`];
//! - relaxation q -> q exp(-dt/tau) every step, the loss booked in [`ChargeLedger::dissipated`].
//!
//! Conservation: sum(q) + to_ground + dissipated is constant to round-off.

use crate::EPSILON_0;
use crate::Params;
use crate::contact::WallContactHistory;
use crate::neighbour::NeighbourList;
use crate::state::{Clock, ContactEvents, Particles, Partner, Walls};
use bevy_ecs::prelude::*;
use serde::{Deserialize, Serialize};

/// When the condenser transfer happens.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum ChargingTiming {
    /// Once per collision when the contact ends, dS = S_m (the paper's wording).
    #[default]
    #[serde(alias = "per_collision")]
    PerCollision,
    /// On every increase of the contact area, dS = S(t) - S_max so far (Kolehmainen-type).
    #[serde(alias = "incremental")]
    Incremental,
}

/// Parameters of the `condenser_charging` system (also the resource it runs with).
#[derive(Resource, Clone, Debug, PartialEq, Serialize, Deserialize, Params)]
#[serde(default, deny_unknown_fields)]
pub struct CondenserCharging {
    /// Charge transfer coefficient k_s.
    #[param(unit = "C/(m^2 V)", default = 1e-4, above = 0.0)]
    pub k_s: f64,
    /// Particle-particle cut-off gap z_pp.
    #[param(unit = "m", default = 260e-9, above = 0.0)]
    pub z_pp: f64,
    /// Particle-wall cut-off gap z_pw.
    #[param(unit = "m", default = 130e-9, above = 0.0)]
    pub z_pw: f64,
    /// Wall factor xi of the particle-conducting wall induced potential.
    #[param(unit = "-", default = 2.0, above = 0.0)]
    pub xi: f64,
    /// `PerCollision` (on contact end, dS = S_m; alias `per_collision`) or `Incremental` (on
    /// area gains; alias `incremental`).
    #[param(unit = "-", default = ChargingTiming::PerCollision)]
    pub timing: ChargingTiming,
    /// Apply the air-breakdown cap |q|/A <= sigma_max.
    #[param(unit = "-", default = false)]
    pub breakdown: bool,
    /// Breakdown surface charge density sigma_max (used with `breakdown: true`, then > 0).
    #[param(unit = "C/m^2", default = 2.7e-5)]
    pub sigma_max: f64,
    /// Charge relaxation time tau; `None`: no relaxation.
    #[param(unit = "s", default = None, above = 0.0)]
    pub relaxation_time: Option<f64>,
    /// Extra factor on every contact area before the transfer. With a softened stiffness
    /// (scenario `stiffness_factor` f < 1) the `condenser_charging` system multiplies it by
    /// f^(2/5) by itself, which restores the real-modulus areas of impacts (the peak Hertz
    /// contact area of an impact at a given speed scales as E*^(-2/5)).
    #[param(unit = "-", default = 1.0, above = 0.0)]
    pub area_scale: f64,
}

/// Where charge that left the particles went. Persisted in checkpoints.
#[derive(Resource, Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ChargeLedger {
    /// Net charge moved from the particles into grounded (conducting) walls \[C\].
    pub to_ground: f64,
    /// Charge removed by air breakdown and relaxation \[C\] (0 unless those are switched on).
    pub dissipated: f64,
}

impl ChargeLedger {
    /// All charge that left the particles \[C\]: sum(q) + total() is conserved.
    pub fn total(&self) -> f64 {
        self.to_ground + self.dissipated
    }
}

/// Surface area A = 4 pi R^2 [m^2] of a sphere of radius `radius`.
#[inline(always)]
pub fn surface_area(radius: f64) -> f64 {
    4.0 * std::f64::consts::PI * radius * radius
}

impl CondenserCharging {
    /// The check the ranges of [`Params`] cannot state: `sigma_max` > 0 when `breakdown` is on
    /// (the message names the field).
    pub fn validate(&self) -> Result<(), String> {
        if self.breakdown && !(self.sigma_max.is_finite() && self.sigma_max > 0.0) {
            return Err(format!(
                "sigma_max must be finite and > 0 [C/m^2] with breakdown: true, got {}",
                self.sigma_max
            ));
        }
        Ok(())
    }

    /// Charge dq \[C\] moved from particle i to particle j by a contact area `ds` [m^2]:
    /// dq = k_s dS ((phi_i - phi_j) - (z_pp/eps0)(q_j/A_j - q_i/A_i)).
    #[inline]
    #[allow(clippy::too_many_arguments)]
    pub fn pair_transfer(
        &self,
        ds: f64,
        phi_i: f64,
        q_i: f64,
        area_i: f64,
        phi_j: f64,
        q_j: f64,
        area_j: f64,
    ) -> f64 {
        let induced = self.z_pp / EPSILON_0 * (q_j / area_j - q_i / area_i);
        self.k_s * ds * ((phi_i - phi_j) - induced)
    }

    /// Charge dq \[C\] moved from a particle into a conducting wall by a contact area `ds` [m^2]:
    /// dq = k_s dS ((phi_p - phi_w) + (xi z_pw/eps0) q/A).
    #[inline]
    pub fn wall_transfer(&self, ds: f64, phi_p: f64, q: f64, area: f64, phi_w: f64) -> f64 {
        let induced = -(self.xi * self.z_pw / EPSILON_0) * q / area;
        self.k_s * ds * ((phi_p - phi_w) - induced)
    }

    /// Equilibrium charge \[C\] of a particle of radius `radius` after many impacts on a conducting
    /// wall: q_eq = -eps0 A (phi_p - phi_w) / (xi z_pw).
    pub fn wall_equilibrium_charge(&self, phi_p: f64, phi_w: f64, radius: f64) -> f64 {
        -EPSILON_0 * surface_area(radius) * (phi_p - phi_w) / (self.xi * self.z_pw)
    }

    /// Ratio (q_{n+1} - q_eq)/(q_n - q_eq) = 1 - k_s S xi z_pw/(eps0 A) of identical wall impacts of
    /// contact area `area` [m^2].
    pub fn wall_impact_ratio(&self, area: f64, radius: f64) -> f64 {
        1.0 - self.k_s * area * self.xi * self.z_pw / (EPSILON_0 * surface_area(radius))
    }

    /// Charge dq \[C\] that one contact event of particle `i` with `partner` over the area `ds`
    /// moves away from i (into particle j, or into a conducting wall; 0 for an insulating wall),
    /// with the charges `charge` (by particle index) before it.
    #[inline]
    pub fn event_charge(
        &self,
        p: &Particles,
        charge: &[f64],
        walls: &Walls,
        i: usize,
        partner: Partner,
        ds: f64,
    ) -> f64 {
        let area_i = surface_area(p.radius[i]);
        match partner {
            Partner::Particle(j) => {
                let j = j as usize;
                self.pair_transfer(
                    ds,
                    p.work_function[i],
                    charge[i],
                    area_i,
                    p.work_function[j],
                    charge[j],
                    surface_area(p.radius[j]),
                )
            }
            Partner::Wall(w) => {
                let wall = &walls.walls[w as usize];
                if !wall.conductive {
                    return 0.0;
                }
                self.wall_transfer(
                    ds,
                    p.work_function[i],
                    charge[i],
                    area_i,
                    wall.material.work_function,
                )
            }
        }
    }

    /// Moves charge for one contact event of particle `i` with `partner` over the area `ds`
    /// ([`Self::event_charge`]). Charge into a conducting wall goes to `ledger.to_ground`;
    /// non-conducting walls exchange nothing.
    #[inline]
    pub fn transfer(
        &self,
        p: &mut Particles,
        walls: &Walls,
        ledger: &mut ChargeLedger,
        i: usize,
        partner: Partner,
        ds: f64,
    ) {
        let dq = self.event_charge(p, &p.charge, walls, i, partner, ds);
        let area_i = surface_area(p.radius[i]);
        match partner {
            Partner::Particle(j) => {
                let j = j as usize;
                p.charge[i] -= dq;
                p.charge[j] += dq;
                if self.breakdown {
                    let area_j = surface_area(p.radius[j]);
                    ledger.dissipated +=
                        self.cap(&mut p.charge[i], area_i) + self.cap(&mut p.charge[j], area_j);
                }
            }
            Partner::Wall(w) => {
                if !walls.walls[w as usize].conductive {
                    return;
                }
                p.charge[i] -= dq;
                ledger.to_ground += dq;
                if self.breakdown {
                    ledger.dissipated += self.cap(&mut p.charge[i], area_i);
                }
            }
        }
    }

    /// Clips |q| to sigma_max A; returns the charge removed.
    #[inline]
    fn cap(&self, q: &mut f64, area: f64) -> f64 {
        let limit = self.sigma_max * area;
        let clipped = q.clamp(-limit, limit);
        let removed = *q - clipped;
        *q = clipped;
        removed
    }

    /// Applies the contact events of this step in event order (`ended` for `per_collision`,
    /// `area_gains` for `incremental`).
    pub fn apply_events(
        &self,
        events: &ContactEvents,
        walls: &Walls,
        p: &mut Particles,
        ledger: &mut ChargeLedger,
    ) {
        let scale = self.area_scale;
        match self.timing {
            ChargingTiming::PerCollision => {
                for e in &events.ended {
                    self.transfer(
                        p,
                        walls,
                        ledger,
                        e.i as usize,
                        e.partner,
                        scale * e.max_area,
                    );
                }
            }
            ChargingTiming::Incremental => {
                for e in &events.area_gains {
                    self.transfer(p, walls, ledger, e.i as usize, e.partner, scale * e.gain);
                }
            }
        }
    }

    /// Relaxation over a time `dt` \[s\]: q -> q exp(-dt/tau) (no-op without a relaxation time).
    pub fn relax(&self, dt: f64, p: &mut Particles, ledger: &mut ChargeLedger) {
        if let Some(tau) = self.relaxation_time {
            let factor = (-dt / tau).exp();
            for q in &mut p.charge {
                let new = *q * factor;
                ledger.dissipated += *q - new;
                *q = new;
            }
        }
    }

    /// Sets the contact-event recording this timing needs.
    pub fn enable_events(&self, events: &mut ContactEvents) {
        match self.timing {
            ChargingTiming::PerCollision => events.record_ends = true,
            ChargingTiming::Incremental => events.record_area_gains = true,
        }
    }
}

/// System: applies the condenser transfer of this step's contact events, then relaxation.
/// Must run every DEM step (the events are rewritten by the contact system each step), in
/// [`crate::StepSet::ChargeTransfer`], after the contact forces.
pub fn condenser_charging(
    model: Res<CondenserCharging>,
    clock: Res<Clock>,
    walls: Res<Walls>,
    events: Res<ContactEvents>,
    mut particles: ResMut<Particles>,
    mut ledger: ResMut<ChargeLedger>,
) {
    let (p, ledger) = (&mut *particles, &mut *ledger);
    model.apply_events(&events, &walls, p, ledger);
    model.relax(clock.dt, p, ledger);
}

/// Charge moved by contacts, booked by how long each contact lasted: a measurement (not a
/// system of the step) that tells impacts from sustained contacts, over the resources of a run's
/// world. [`Self::begin`] notes the
/// contacts already touching (their durations are unknown); then call [`Self::before_step`] and
/// [`Self::after_step`] around each step of a run with `condenser_charging` (per-collision
/// timing). A contact lasts from the first step whose contact pass finds it touching to the step
/// in which it ends (an entry of [`ContactEvents::ended`]): `end - start` steps. The charge it
/// moved is replayed from the charges before the step in event order, exactly as
/// [`CondenserCharging::apply_events`] moves it (no breakdown cap, no relaxation), and
/// [`Self::replay_error`] holds the largest difference from the particles' charges.
#[derive(Clone, Debug, Default)]
pub struct ChargeByDuration {
    /// Upper edges of the duration bins \[s\], ascending; one more bin holds the longer contacts.
    pub edges: Vec<f64>,
    /// |dq| moved by the contacts of each bin \[C\].
    pub moved: Vec<f64>,
    /// Contacts that ended, per bin.
    pub contacts: Vec<u64>,
    /// |dq| moved by contacts already touching when the measurement began (durations unknown).
    pub moved_before_start: f64,
    /// Largest |replayed - actual| charge after a step \[C\] (0 when the replay is exact).
    pub replay_error: f64,
    /// Step each ongoing contact was first seen touching (`None`: touching at the start), by
    /// (particle id, partner id) with partner id = particle id or `u64::MAX - wall`.
    started: std::collections::HashMap<(u64, u64), Option<u64>>,
    /// Charge and id of each particle before the step, by index.
    before: Vec<(u64, f64)>,
}

impl ChargeByDuration {
    /// A measurement with duration bins of upper edges `edges` \[s\].
    pub fn new(edges: Vec<f64>) -> Self {
        let bins = edges.len() + 1;
        ChargeByDuration {
            edges,
            moved: vec![0.0; bins],
            contacts: vec![0; bins],
            ..Default::default()
        }
    }

    /// Notes the contacts touching now, by the particle pairs (i, j) and (particle, wall)
    /// pairs touching: their durations are unknown, their charge goes to `moved_before_start`.
    pub fn begin(&mut self, world: &World) {
        self.note_touching(world, None);
    }

    /// Remembers the charges before a step of the run in `world`.
    pub fn before_step(&mut self, world: &World) {
        let p = world.resource::<Particles>();
        self.before.clear();
        self.before
            .extend(p.id.iter().copied().zip(p.charge.iter().copied()));
    }

    /// Books the contacts of the run in `world` that ended in the step just taken (its
    /// [`ContactEvents`], replayed with its [`CondenserCharging`]) and notes the ones now
    /// touching.
    pub fn after_step(&mut self, world: &World) {
        let model = world.resource::<CondenserCharging>();
        let p = world.resource::<Particles>();
        let walls = world.resource::<Walls>();
        let events = world.resource::<ContactEvents>();
        let clock = world.resource::<Clock>();
        let (step, dt) = (clock.step, clock.dt);
        // The charges before the step in this step's particle order (a list build may have
        // renumbered the particles).
        let mut charge: Vec<f64> = if self.before.iter().map(|b| b.0).eq(p.id.iter().copied()) {
            self.before.iter().map(|b| b.1).collect()
        } else {
            let by_id: std::collections::HashMap<u64, f64> = self.before.iter().copied().collect();
            p.id.iter().map(|id| by_id[id]).collect()
        };
        for e in &events.ended {
            let i = e.i as usize;
            let dq = model.event_charge(
                p,
                &charge,
                walls,
                i,
                e.partner,
                model.area_scale * e.max_area,
            );
            charge[i] -= dq;
            if let Partner::Particle(j) = e.partner {
                charge[j as usize] += dq;
            }
            match self.started.remove(&contact_key(p, i, e.partner)) {
                Some(Some(start)) => {
                    let duration = (step - start) as f64 * dt;
                    let bin = self
                        .edges
                        .iter()
                        .take_while(|&&edge| duration > edge)
                        .count();
                    self.moved[bin] += dq.abs();
                    self.contacts[bin] += 1;
                }
                _ => self.moved_before_start += dq.abs(),
            }
        }
        let error = charge
            .iter()
            .zip(&p.charge)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        self.replay_error = self.replay_error.max(error);
        self.note_touching(world, Some(step));
    }

    /// Records `start` for every contact touching in `world` not yet recorded: the touching
    /// pairs of its [`NeighbourList`] and the touching particle-wall pairs of its
    /// [`WallContactHistory`].
    fn note_touching(&mut self, world: &World, start: Option<u64>) {
        let p = world.resource::<Particles>();
        let all_walls = &world.resource::<Walls>().walls;
        let pairs = world
            .resource::<NeighbourList>()
            .touching_pairs()
            .map(|(i, j)| (i, Partner::Particle(j as u32)));
        let walls = world
            .resource::<WallContactHistory>()
            .touching(all_walls, |_| true)
            .map(|(i, w)| (i, Partner::Wall(w as u16)));
        for (i, partner) in pairs.chain(walls) {
            self.started
                .entry(contact_key(p, i, partner))
                .or_insert(start);
        }
    }

    /// Share of the booked |dq| (contacts of known duration) moved by contacts longer than
    /// `duration` \[s\] (which must be one of the edges).
    pub fn share_longer_than(&self, duration: f64) -> f64 {
        let k = self
            .edges
            .iter()
            .take_while(|&&edge| edge <= duration)
            .count();
        let total: f64 = self.moved.iter().sum();
        if total > 0.0 {
            self.moved[k..].iter().sum::<f64>() / total
        } else {
            0.0
        }
    }
}

/// The key of a contact in [`ChargeByDuration`]: the two particle ids, ascending, or the particle
/// id and `u64::MAX - wall`.
fn contact_key(p: &Particles, i: usize, partner: Partner) -> (u64, u64) {
    match partner {
        Partner::Particle(j) => {
            let (a, b) = (p.id[i], p.id[j as usize]);
            (a.min(b), a.max(b))
        }
        Partner::Wall(w) => (p.id[i], u64::MAX - w as u64),
    }
}

/// Total positive charge sum(q > 0) \[C\].
pub fn positive_charge(p: &Particles) -> f64 {
    p.charge.iter().filter(|q| **q > 0.0).sum()
}

/// Total negative charge sum(q < 0) \[C\] (a negative number).
pub fn negative_charge(p: &Particles) -> f64 {
    p.charge.iter().filter(|q| **q < 0.0).sum()
}

/// Net charge sum(q) \[C\].
pub fn net_charge(p: &Particles) -> f64 {
    p.charge.iter().sum()
}

/// Mean charge \[C\] of the particles of species `species` (0 when there are none).
pub fn mean_charge(p: &Particles, species: u16) -> f64 {
    let (mut sum, mut count) = (0.0, 0usize);
    for (q, s) in p.charge.iter().zip(&p.species) {
        if *s == species {
            sum += q;
            count += 1;
        }
    }
    if count == 0 { 0.0 } else { sum / count as f64 }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::state::{AreaGain, ContactEnd, Material, Species, Wall};
    use glam::DVec3;

    fn material(phi: f64) -> Material {
        Material {
            name: "m".into(),
            youngs_modulus: 8.9e9,
            poisson_ratio: 0.3,
            density: 1500.0,
            friction: 0.3,
            work_function: phi,
        }
    }

    fn particles(phis: &[f64], radius: f64) -> Particles {
        let mut p = Particles::default();
        for (k, &phi) in phis.iter().enumerate() {
            let s = Species {
                name: format!("s{k}"),
                material: material(phi),
                radius,
            };
            p.push(
                k as u64 + 1,
                k as u16,
                &s,
                radius,
                DVec3::new(k as f64 * 2.0 * radius, 0.0, 0.0),
            );
        }
        p
    }

    fn column_wall(conductive: bool) -> Walls {
        let mut m = material(3.5);
        m.youngs_modulus = 210e9;
        Walls {
            walls: vec![Wall {
                name: "floor".into(),
                normal: DVec3::Y,
                offset: 0.0,
                material: m,
                conductive,
            }],
        }
    }

    /// The two equilibrium charges of docs/physics.md section 3: q_eq = -eps0 A dphi/(xi z_pw) with R = 50 um.
    /// Tolerance 1e-3 relative: docs/physics.md gives three significant digits.
    #[test]
    fn wall_equilibrium_charges_match_the_spec_values() {
        let m = CondenserCharging::default();
        let q41 = m.wall_equilibrium_charge(4.1, 3.5, 50e-6);
        let q59 = m.wall_equilibrium_charge(5.9, 3.5, 50e-6);
        assert!((q41 / -6.42e-13 - 1.0).abs() < 1e-3, "{q41}");
        assert!((q59 / -2.57e-12 - 1.0).abs() < 1e-3, "{q59}");
    }

    /// Repeated identical impacts follow q_n = q_eq + (q_0 - q_eq) r^n. The event-driven update is
    /// the same affine map evaluated in a different order, so the two agree to a few ulp of q_eq
    /// per impact: 1e-12 relative after 200 impacts is far above that and far below any modelling
    /// error.
    #[test]
    fn repeated_wall_impacts_follow_the_closed_form() {
        let m = CondenserCharging::default();
        let walls = column_wall(true);
        for phi in [4.1, 5.9] {
            let radius = 50e-6;
            let mut p = particles(&[phi], radius);
            p.charge[0] = 3e-13;
            let mut ledger = ChargeLedger::default();
            let area = 0.02 * surface_area(radius);
            let events = ContactEvents {
                record_ends: true,
                ended: vec![ContactEnd {
                    i: 0,
                    partner: Partner::Wall(0),
                    max_area: area,
                }],
                ..Default::default()
            };
            let (q0, q_eq, r) = (
                p.charge[0],
                m.wall_equilibrium_charge(phi, 3.5, radius),
                m.wall_impact_ratio(area, radius),
            );
            for n in 1..=200 {
                m.apply_events(&events, &walls, &mut p, &mut ledger);
                let closed = q_eq + (q0 - q_eq) * r.powi(n);
                assert!(
                    (p.charge[0] - closed).abs() <= 1e-12 * q_eq.abs(),
                    "n={n}: {} vs {closed}",
                    p.charge[0]
                );
                // Conservation: what left the particle is on the ledger.
                assert!(
                    (p.charge[0] + ledger.to_ground - q0).abs() <= 1e-15 * q_eq.abs() * n as f64
                );
            }
        }
    }

    /// Non-conducting walls exchange no charge (documented choice).
    #[test]
    fn insulating_walls_exchange_no_charge() {
        let m = CondenserCharging::default();
        let walls = column_wall(false);
        let mut p = particles(&[5.9], 50e-6);
        let mut ledger = ChargeLedger::default();
        let events = ContactEvents {
            ended: vec![ContactEnd {
                i: 0,
                partner: Partner::Wall(0),
                max_area: 1e-10,
            }],
            ..Default::default()
        };
        m.apply_events(&events, &walls, &mut p, &mut ledger);
        assert_eq!(p.charge[0], 0.0);
        assert_eq!(ledger, ChargeLedger::default());
    }

    /// An unlike pair pressed together repeatedly goes to dV = 0:
    /// phi_i - phi_j = (z_pp/eps0)(q_j/A_j - q_i/A_i), with q_i = -q_j for a neutral start, so
    /// q_j = eps0 A (phi_i - phi_j)/(2 z_pp). The map contracts by 1 - 2 k_s S z_pp/(eps0 A) per
    /// contact; after 400 contacts with S = 0.02 A the remaining distance is < 1e-16 relative, so
    /// the tolerance 1e-12 relative covers accumulated round-off only. Each step conserves charge
    /// to round-off (1e-27 C against 1e-12 C charges).
    #[test]
    fn unlike_pair_goes_to_the_equilibrium_of_its_dv() {
        for timing in [ChargingTiming::PerCollision, ChargingTiming::Incremental] {
            let m = CondenserCharging {
                timing,
                ..Default::default()
            };
            let radius = 50e-6;
            let mut p = particles(&[5.9, 4.1], radius);
            let mut ledger = ChargeLedger::default();
            let area = 0.02 * surface_area(radius);
            let partner = Partner::Particle(1);
            let events = ContactEvents {
                ended: vec![ContactEnd {
                    i: 0,
                    partner,
                    max_area: area,
                }],
                area_gains: vec![AreaGain {
                    i: 0,
                    partner,
                    gain: area,
                }],
                ..Default::default()
            };
            for _ in 0..400 {
                m.apply_events(&events, &Walls::default(), &mut p, &mut ledger);
                assert!((p.charge[0] + p.charge[1]).abs() < 1e-27);
            }
            let q_eq = EPSILON_0 * surface_area(radius) * (5.9 - 4.1) / (2.0 * m.z_pp);
            assert!(
                (p.charge[1] / q_eq - 1.0).abs() < 1e-12,
                "{timing:?}: {} vs {q_eq}",
                p.charge[1]
            );
            assert!((p.charge[0] / -q_eq - 1.0).abs() < 1e-12);
            let dv = (5.9 - 4.1)
                - m.z_pp / EPSILON_0 * (p.charge[1] - p.charge[0]) / surface_area(radius);
            assert!(dv.abs() < 1e-9, "dV = {dv} V");
        }
    }

    /// Breakdown caps |q|/A at sigma_max and books the excess; conservation still closes.
    #[test]
    fn breakdown_caps_surface_charge_and_books_the_excess() {
        let m = CondenserCharging {
            breakdown: true,
            sigma_max: 1e-6,
            ..Default::default()
        };
        let radius = 50e-6;
        let mut p = particles(&[5.9], radius);
        let mut ledger = ChargeLedger::default();
        let events = ContactEvents {
            ended: vec![ContactEnd {
                i: 0,
                partner: Partner::Wall(0),
                max_area: 0.1 * surface_area(radius),
            }],
            ..Default::default()
        };
        for _ in 0..50 {
            m.apply_events(&events, &column_wall(true), &mut p, &mut ledger);
        }
        let limit = 1e-6 * surface_area(radius);
        assert!(
            (p.charge[0] + limit).abs() <= 1e-15 * limit,
            "{} vs {}",
            p.charge[0],
            -limit
        );
        assert!(ledger.dissipated != 0.0);
        // Round-off of 100 additions to ledgers of size |to_ground| ~ |dissipated|.
        let booked = ledger.to_ground.abs() + ledger.dissipated.abs();
        assert!((p.charge[0] + ledger.total()).abs() <= 1e-14 * booked);
    }

    /// Relaxation multiplies by exp(-dt/tau) and books the loss.
    #[test]
    fn relaxation_decays_charge_exponentially() {
        let m = CondenserCharging {
            relaxation_time: Some(1e-3),
            ..Default::default()
        };
        let mut p = particles(&[5.9, 4.1], 50e-6);
        p.charge = vec![1e-12, -3e-12];
        let mut ledger = ChargeLedger::default();
        for _ in 0..1000 {
            m.relax(1e-6, &mut p, &mut ledger);
        }
        let f = (-1.0f64).exp();
        assert!((p.charge[0] / (1e-12 * f) - 1.0).abs() < 1e-12);
        assert!((net_charge(&p) + ledger.dissipated - (-2e-12)).abs() < 1e-26);
    }

    #[test]
    fn charge_sums() {
        let mut p = particles(&[5.9, 4.1, 5.9], 50e-6);
        p.charge = vec![1e-12, -3e-12, 2e-12];
        assert_eq!(positive_charge(&p), 3e-12);
        assert_eq!(negative_charge(&p), -3e-12);
        assert_eq!(mean_charge(&p, 1), -3e-12);
        assert_eq!(mean_charge(&p, 7), 0.0);
    }

    #[test]
    fn validation_names_the_field() {
        let m = CondenserCharging {
            z_pw: -1.0,
            ..Default::default()
        };
        assert!(m.check_ranges().unwrap_err().contains("z_pw"));
        let m = CondenserCharging {
            breakdown: true,
            sigma_max: 0.0,
            ..Default::default()
        };
        assert!(m.validate().unwrap_err().contains("sigma_max"));
        let m = CondenserCharging::default();
        assert!(m.check_ranges().is_ok() && m.validate().is_ok());
    }
}
