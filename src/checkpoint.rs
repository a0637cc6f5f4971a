//! Checkpoints: the whole state of a run (every persisted resource: particles with charges and
//! contact history, wall contacts, gas field, charge ledger, stored multi-rate forces, counters,
//! the time series so far, the step count) in one file, written atomically so that the previous
//! checkpoint stays valid until the new one is complete. The file ends in an FNV-1a checksum; a
//! corrupted, truncated or incompatible file is refused with a clear error. There is no random
//! number generator state to carry: randomness is used only when particles are inserted.

use crate::output::write_atomic;
use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

const MAGIC: &str = "TRIBOFLOW-CHECKPOINT";
/// Bumped whenever the layout of a persisted resource changes (2: the neighbour list no longer
/// stores reduced radii and masses; 3: its cross-chunk transpose lists only the particles that
/// have such pairs; 4: the Coulomb list has cost-balanced row chunks and its reference positions
/// in slot order).
pub const CHECKPOINT_FORMAT: u32 = 4;

#[derive(Serialize, Deserialize)]
pub struct Checkpoint {
    magic: String,
    format: u32,
    pub triboflow_version: String,
    /// The resolved scenario (RON).
    pub scenario: String,
    pub step: u64,
    pub state: BTreeMap<String, Vec<u8>>,
}

fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf29ce484222325u64, |h, &b| {
        (h ^ b as u64).wrapping_mul(0x100000001b3)
    })
}

impl Checkpoint {
    pub fn new(scenario: String, step: u64, state: BTreeMap<String, Vec<u8>>) -> Self {
        Checkpoint {
            magic: MAGIC.into(),
            format: CHECKPOINT_FORMAT,
            triboflow_version: env!("CARGO_PKG_VERSION").into(),
            scenario,
            step,
            state,
        }
    }

    /// Writes the checkpoint atomically (`path.tmp`, then rename).
    pub fn write(&self, path: &Path) -> Result<()> {
        let mut bytes = bincode::serialize(self)?;
        let sum = fnv1a(&bytes);
        bytes.extend_from_slice(&sum.to_le_bytes());
        write_atomic(path, &bytes)
    }

    /// Reads and verifies a checkpoint.
    pub fn read(path: &Path) -> Result<Self> {
        let bytes = std::fs::read(path)
            .with_context(|| format!("cannot read checkpoint {}", path.display()))?;
        if bytes.len() < 8 {
            bail!("{}: not a triboflow checkpoint (too short)", path.display());
        }
        let (body, sum) = bytes.split_at(bytes.len() - 8);
        if fnv1a(body) != u64::from_le_bytes(sum.try_into().unwrap()) {
            bail!(
                "{}: checkpoint is corrupted (checksum mismatch); it cannot be resumed",
                path.display()
            );
        }
        let c: Checkpoint = bincode::deserialize(body)
            .with_context(|| format!("{}: checkpoint cannot be decoded", path.display()))?;
        if c.magic != MAGIC {
            bail!("{}: not a triboflow checkpoint", path.display());
        }
        if c.format != CHECKPOINT_FORMAT {
            bail!(
                "{}: checkpoint format {} was written by triboflow {}; this build reads format {CHECKPOINT_FORMAT}",
                path.display(),
                c.format,
                c.triboflow_version
            );
        }
        Ok(c)
    }
}
