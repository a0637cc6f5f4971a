//! Checkpoints: the whole state of a run (every persisted resource: particles with charges and
//! contact history, wall contacts, gas field, charge ledger, stored multi-rate forces, counters,
//! the time series so far, the step count) in one file, written atomically so that the previous
//! checkpoint stays valid until the new one is complete. There is no random number generator
//! state to carry: randomness is used only when particles are inserted.
//!
//! Layout: a header of fixed width — the length of the magic string (`u64` little-endian, 20),
//! the magic string `TRIBOFLOW-CHECKPOINT` and the format version (`u32` little-endian) — then
//! the body in the encoding of that format, then the FNV-1a checksum (`u64` little-endian) of
//! everything before it. A corrupted, truncated or unknown-format file is refused with a clear
//! error. This build writes format [`CHECKPOINT_FORMAT`] (postcard) and also reads format 4
//! (bincode 1.3's encoding, [`format4`]), so runs checkpointed by earlier builds resume, and
//! their next checkpoint is written in the new format.

mod format4;

use crate::files::write_atomic;
use anyhow::{Context, Result, bail};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

const MAGIC: &str = "TRIBOFLOW-CHECKPOINT";
/// Bumped whenever the layout of a persisted resource or of the file changes (2: the neighbour
/// list no longer stores reduced radii and masses; 3: its cross-chunk transpose lists only the
/// particles that have such pairs; 4: the Coulomb list has cost-balanced row chunks and its
/// reference positions in slot order; 5: postcard instead of bincode 1.3, same resources).
pub const CHECKPOINT_FORMAT: u32 = 5;
/// The last format in bincode 1.3's encoding, still read.
const BINCODE_FORMAT: u32 = 4;

/// How the bytes of the persisted resources (and the checkpoint body) are encoded.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Encoding {
    /// postcard 1 (format 5): varint integers and lengths, IEEE little-endian floats.
    Postcard,
    /// bincode 1.3's default encoding (format 4), read only.
    Bincode1,
}

impl Encoding {
    /// Encodes `value` as this build writes it (postcard).
    pub fn encode<T: Serialize + ?Sized>(value: &T) -> Result<Vec<u8>> {
        Ok(postcard::to_stdvec(value)?)
    }

    /// Decodes bytes of this encoding.
    pub fn decode<T: DeserializeOwned>(self, bytes: &[u8]) -> Result<T> {
        Ok(match self {
            Encoding::Postcard => postcard::from_bytes(bytes)?,
            Encoding::Bincode1 => format4::from_bytes(bytes)?,
        })
    }
}

/// The persisted resources of a run by name, each encoded on its own, and their encoding.
#[derive(Clone, Debug)]
pub struct State {
    pub encoding: Encoding,
    pub resources: BTreeMap<String, Vec<u8>>,
}

impl State {
    /// Decodes resource `name`.
    pub fn decode<T: DeserializeOwned>(&self, name: &str) -> Result<T> {
        let bytes = self
            .resources
            .get(name)
            .with_context(|| format!("checkpoint has no `{name}`"))?;
        self.encoding.decode(bytes)
    }
}

pub struct Checkpoint {
    pub triboflow_version: String,
    /// The resolved scenario (RON).
    pub scenario: String,
    pub step: u64,
    pub state: State,
}

/// The body of a checkpoint after the header (formats 4 and 5; format 4 began with the magic
/// string and the format, which the header now reads).
#[derive(Serialize, Deserialize)]
struct Body {
    triboflow_version: String,
    scenario: String,
    step: u64,
    state: BTreeMap<String, Vec<u8>>,
}

fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf29ce484222325u64, |h, &b| {
        (h ^ b as u64).wrapping_mul(0x100000001b3)
    })
}

/// Length of the header: the magic string's `u64` length, the string, the `u32` format.
const HEADER: usize = 8 + MAGIC.len() + 4;

impl Checkpoint {
    /// A checkpoint of this build's format; `state` as [`crate::Simulation::save_state`] gives it.
    pub fn new(scenario: String, step: u64, state: State) -> Self {
        Checkpoint {
            triboflow_version: env!("CARGO_PKG_VERSION").into(),
            scenario,
            step,
            state,
        }
    }

    /// Writes the checkpoint atomically (`path.tmp`, then rename) in format
    /// [`CHECKPOINT_FORMAT`].
    pub fn write(&self, path: &Path) -> Result<()> {
        if self.state.encoding != Encoding::Postcard {
            bail!("a checkpoint is written only with resources in this build's encoding");
        }
        let mut bytes = Vec::with_capacity(HEADER);
        bytes.extend_from_slice(&(MAGIC.len() as u64).to_le_bytes());
        bytes.extend_from_slice(MAGIC.as_bytes());
        bytes.extend_from_slice(&CHECKPOINT_FORMAT.to_le_bytes());
        postcard::to_io(
            &Body {
                triboflow_version: self.triboflow_version.clone(),
                scenario: self.scenario.clone(),
                step: self.step,
                state: self.state.resources.clone(),
            },
            &mut bytes,
        )?;
        let sum = fnv1a(&bytes);
        bytes.extend_from_slice(&sum.to_le_bytes());
        write_atomic(path, &bytes)
    }

    /// Reads and verifies a checkpoint of format [`CHECKPOINT_FORMAT`] or 4.
    pub fn read(path: &Path) -> Result<Self> {
        let bytes = std::fs::read(path)
            .with_context(|| format!("cannot read checkpoint {}", path.display()))?;
        if bytes.len() < HEADER + 8 {
            bail!("{}: not a triboflow checkpoint (too short)", path.display());
        }
        let (body, sum) = bytes.split_at(bytes.len() - 8);
        if fnv1a(body) != u64::from_le_bytes(sum.try_into().unwrap()) {
            bail!(
                "{}: checkpoint is corrupted (checksum mismatch); it cannot be resumed",
                path.display()
            );
        }
        let (header, body) = body.split_at(HEADER);
        if header[..8] != (MAGIC.len() as u64).to_le_bytes()
            || &header[8..HEADER - 4] != MAGIC.as_bytes()
        {
            bail!("{}: not a triboflow checkpoint", path.display());
        }
        let format = u32::from_le_bytes(header[HEADER - 4..].try_into().unwrap());
        let encoding = match format {
            CHECKPOINT_FORMAT => Encoding::Postcard,
            BINCODE_FORMAT => Encoding::Bincode1,
            other => bail!(
                "{}: checkpoint format {other} is not one this build reads (formats {BINCODE_FORMAT} and {CHECKPOINT_FORMAT}); resume it with the triboflow build that wrote it",
                path.display()
            ),
        };
        let b: Body = encoding
            .decode(body)
            .with_context(|| format!("{}: checkpoint cannot be decoded", path.display()))?;
        Ok(Checkpoint {
            triboflow_version: b.triboflow_version,
            scenario: b.scenario,
            step: b.step,
            state: State {
                encoding,
                resources: b.state,
            },
        })
    }
}
