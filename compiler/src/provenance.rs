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

/// Decoding claims at most this many bytes of memory, so that a corrupt
/// length prefix is an error value, not an attempt at a huge allocation
/// (which aborts the process). Real provenances are a few hundred bytes.
const DECODE_LIMIT: usize = 1 << 20;

pub fn decode(bytes: &[u8]) -> Result<Provenance, ProvenanceError> {
    let cfg = bincode::config::standard()
        .with_little_endian()
        .with_fixed_int_encoding()
        .with_limit::<DECODE_LIMIT>();
    let (p, used): (Provenance, usize) = bincode::serde::decode_from_slice(bytes, cfg)
        .map_err(|e| ProvenanceError::Decode(e.to_string()))?;
    if used != bytes.len() {
        return Err(ProvenanceError::Trailing(bytes.len() - used));
    }
    Ok(p)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Garbage whose length prefixes claim gigabytes is refused with an
    /// error (before the limit, this aborted the process on allocation).
    #[test]
    fn garbage_is_an_error_not_an_abort() {
        for fill in [0xFFu8, 0x7F, 0x01] {
            let bytes = vec![fill; 64];
            assert!(decode(&bytes).is_err());
        }
        let mut huge = vec![0u8; 16];
        huge[..8].copy_from_slice(&(u64::MAX / 2).to_le_bytes());
        assert!(decode(&huge).is_err());
    }
}
