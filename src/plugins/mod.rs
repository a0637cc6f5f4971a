//! The built-in systems, registered by name (see `triboflow systems`).

pub mod charging;
pub mod core;
pub mod gas;

use crate::registry::Registry;
use std::sync::Arc;

/// Registers every built-in system.
pub fn register_builtin(r: &mut Registry) {
    core::register(r);
    charging::register(r);
    gas::register(r);
}

impl Registry {
    /// The systems that ship with triboflow, shared.
    pub fn builtin() -> Arc<Registry> {
        Arc::new(Self::with_builtin())
    }

    /// The systems that ship with triboflow, to extend with [`Registry::register`].
    pub fn with_builtin() -> Registry {
        let mut r = Registry::default();
        register_builtin(&mut r);
        r
    }
}
