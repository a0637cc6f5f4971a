//! `charge_per_contact`: a charge-transfer model of its own, the simplest one: every
//! particle-particle contact that ends moves a fixed charge dq \[C\] from the particle of the
//! lower work function to the one of the higher (electrons flow to the higher work function,
//! which charges negatively, the sign of the condenser model, docs/physics.md), and nothing
//! between particles of equal work functions. Total charge is conserved exactly:
//!
//!   q_high -= dq,   q_low += dq   per ended contact.
//!
//! It reads the contact events of the step (`ContactEvents::ended`, recorded in a fixed order by
//! `hertz_mindlin` once a system asks for them), so it runs in the charge-transfer phase and
//! needs `hertz_mindlin`. Listed in a scenario in place of (or beside) `condenser_charging`:
//!
//! ```ron
//! (name: "charge_per_contact", params: (charge: 1e-16)),
//! ```

use bevy_ecs::prelude::*;
use serde::{Deserialize, Serialize};
use triboflow::systems::StepSet;
use triboflow::systems::state::{ContactEvents, Particles, Partner};
use triboflow::{Install, Params, SystemPlugin};

/// `charge_per_contact` parameters.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, Params)]
#[serde(default, deny_unknown_fields)]
pub struct ChargePerContact {
    /// Charge dq moved per ended contact.
    #[param(unit = "C", default = 1e-16, min = 0.0)]
    pub charge: f64,
}

impl SystemPlugin for ChargePerContact {
    const NAME: &'static str = "charge_per_contact";
    const STEP: StepSet = StepSet::ChargeTransfer;
    const DOC: &'static str = "Fixed charge per ended particle-particle contact: q_high -= dq, q_low += dq (high/low work function).";
    const REQUIRES: &'static [&'static str] = &["hertz_mindlin"];
    fn install(&self, ctx: &mut Install) -> anyhow::Result<()> {
        ctx.world.resource_mut::<ContactEvents>().record_ends = true;
        let dq = self.charge;
        ctx.add_system_each_step(
            move |events: Res<ContactEvents>, mut particles: ResMut<Particles>| {
                let p = &mut *particles;
                for end in &events.ended {
                    let (i, Partner::Particle(j)) = (end.i as usize, end.partner) else {
                        continue;
                    };
                    let j = j as usize;
                    let (phi_i, phi_j) = (p.work_function[i], p.work_function[j]);
                    if phi_i != phi_j {
                        let (high, low) = if phi_i > phi_j { (i, j) } else { (j, i) };
                        p.charge[high] -= dq;
                        p.charge[low] += dq;
                    }
                }
            },
        );
        Ok(())
    }
}
