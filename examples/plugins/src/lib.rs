//! Example plug-ins for triboflow, in a crate of their own: copy this folder, rename the crate,
//! and add systems. Each plug-in is its parameter struct implementing
//! [`triboflow::SystemPlugin`]; [`registry`] registers them beside the built-in systems, and
//! `src/main.rs` is a `triboflow` binary that knows them (docs/PLUGIN_API.md).
//!
//! - [`explicit_euler::ExplicitEuler`] (`explicit_euler`): a second integrator, first order in
//!   time, that gets every force of the step through the force contract
//!   (`triboflow::systems::forces::StepForces`) and so stands in for the built-in `integration`.

pub mod explicit_euler;

use triboflow::Registry;

/// The built-in systems plus this crate's.
pub fn registry() -> Registry {
    let mut r = Registry::with_builtin();
    r.register::<explicit_euler::ExplicitEuler>();
    r
}
