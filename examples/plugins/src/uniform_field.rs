//! A force system plugged in from outside the triboflow crates: a uniform external electric
//! field, F = q E on every particle.
//!
//! It is written over the public ECS components (`Charge`, `Force`), registered under the name
//! `uniform_electric_field` with a typed, serde-deserialised parameter struct, and listed in a
//! scenario like any built-in system:
//!
//! ```ron
//! (name: "uniform_electric_field", params: (field: (1e5, 0, 0))),
//! ```
//!
//! Run it: `cargo run --release -p triboflow-example-plugins -- run
//! examples/plugins/scenarios/uniform_field.ron` (every `triboflow` sub-command works, with this
//! crate's systems added to the registry).

use bevy_ecs::prelude::Query;
use glam::DVec3;
use serde::{Deserialize, Serialize};
use triboflow::systems::StepSet;
use triboflow::systems::components::{Charge, Force};
use triboflow::{Install, Params, SystemPlugin};

/// Parameters of `uniform_electric_field`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Params)]
#[serde(default, deny_unknown_fields)]
pub struct UniformElectricField {
    /// Field vector E (x, y, z).
    #[param(unit = "V/m")]
    pub field: (f64, f64, f64),
}

impl SystemPlugin for UniformElectricField {
    const NAME: &'static str = "uniform_electric_field";
    const STEP: StepSet = StepSet::BodyForces;
    const DOC: &'static str = "Uniform external electric field: F = q E on every particle.";

    fn install(&self, ctx: &mut Install) -> anyhow::Result<()> {
        let e = DVec3::from(self.field);
        ctx.add_component_system(move |mut particles: Query<(&Charge, &mut Force)>| {
            for (q, mut f) in &mut particles {
                f.0 += q.0 * e;
            }
        });
        Ok(())
    }
}
