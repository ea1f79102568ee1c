//! What a table was built from, encoded with bincode.
//!
//! This is the only module that touches bincode (pinned `=2.0.1`; bincode is
//! unmaintained, RUSTSEC-2025-0141, and 3.0 is a tombstone), so swapping the
//! encoding later means changing this file and bumping the table format.

use crate::compile::CompileConfig;
use crate::spec::ShieldSpec;

/// The provenance section of a table.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Provenance {
    /// The shield spec after defaults.
    pub spec: ShieldSpec,
    /// `shieldc` version that built the table.
    pub compiler: String,
    /// Reach-engine tuning used (soundness does not depend on it).
    pub config: CompileConfig,
}

#[derive(Debug, thiserror::Error)]
pub enum ProvenanceError {
    #[error("provenance section does not decode: {0}")]
    Decode(String),
    #[error("provenance section has {0} trailing bytes")]
    Trailing(usize),
}

fn config() -> impl bincode::config::Config {
    bincode::config::standard()
        .with_little_endian()
        .with_fixed_int_encoding()
}

pub fn encode(p: &Provenance) -> Vec<u8> {
    bincode::serde::encode_to_vec(p, config()).expect("provenance encodes")
}

pub fn decode(bytes: &[u8]) -> Result<Provenance, ProvenanceError> {
    let (p, used): (Provenance, usize) = bincode::serde::decode_from_slice(bytes, config())
        .map_err(|e| ProvenanceError::Decode(e.to_string()))?;
    if used != bytes.len() {
        return Err(ProvenanceError::Trailing(bytes.len() - used));
    }
    Ok(p)
}
