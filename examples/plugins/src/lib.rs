//! Example plug-ins for triboflow, in a crate of their own: copy this folder, rename the crate,
//! and add systems. Each plug-in is its parameter struct implementing
//! [`triboflow::SystemPlugin`], its parameters declared once on the fields with
//! `#[derive(triboflow::Params)]` (a `///` doc, `#[param(unit = ..., default = ..., range)]`:
//! the defaults, the list `triboflow systems` prints and the range checks follow from it);
//! [`registry`] registers them beside the built-in systems, and `src/main.rs` is a `triboflow`
//! binary that knows them (docs/PLUGIN_API.md).
//!
//! - [`uniform_field::UniformElectricField`] (`uniform_electric_field`): a body force F = q E,
//!   written over ECS components;
//! - [`charge_per_contact::ChargePerContact`] (`charge_per_contact`): a charge-transfer model of
//!   its own (a fixed charge per ended contact), reading the contact events;
//! - [`explicit_euler::ExplicitEuler`] (`explicit_euler`): a second integrator, first order in
//!   time, that gets every force of the step through the force contract
//!   (`triboflow::systems::forces::StepForces`) and so stands in for the built-in `integration`.
//!
//! Run one: `cargo run --release -p triboflow-example-plugins -- run
//! examples/plugins/scenarios/uniform_field.ron`.

pub mod charge_per_contact;
pub mod explicit_euler;
pub mod uniform_field;

use triboflow::Registry;

/// The built-in systems plus this crate's.
pub fn registry() -> Registry {
    let mut r = Registry::with_builtin();
    r.register::<uniform_field::UniformElectricField>()
        .register::<charge_per_contact::ChargePerContact>()
        .register::<explicit_euler::ExplicitEuler>();
    r
}
