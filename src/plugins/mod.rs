//! The built-in systems, registered by name (see `triboflow systems`).

pub mod charging;
pub mod core;
pub mod gas;

use crate::registry::Registry;

/// Registers every built-in system.
pub fn register_builtin(r: &mut Registry) {
    core::register(r);
    charging::register(r);
    gas::register(r);
}
