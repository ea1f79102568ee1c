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

/// Version of the provenance encoding, written as a little-endian `u32`
/// before the bincode payload. Bump it whenever `Provenance` (or anything
/// it contains, e.g. `CompileConfig`) changes shape, so that a table from
/// another compiler says so instead of failing to decode.
pub const SCHEMA: u32 = 3;

#[derive(Debug, thiserror::Error)]
pub enum ProvenanceError {
    #[error(
        "provenance schema {found} (this shieldc reads schema {SCHEMA}): \
         the table was built by another compiler version; rebuild it"
    )]
    Schema { found: u32 },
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
    let mut out = SCHEMA.to_le_bytes().to_vec();
    out.extend(bincode::serde::encode_to_vec(p, config()).expect("provenance encodes"));
    out
}

/// Decoding claims at most this many bytes of memory, so that a corrupt
/// length prefix is an error value, not an attempt at a huge allocation
/// (which aborts the process). Real provenances are a few hundred bytes.
const DECODE_LIMIT: usize = 1 << 20;

pub fn decode(bytes: &[u8]) -> Result<Provenance, ProvenanceError> {
    let Some((head, bytes)) = bytes.split_first_chunk::<4>() else {
        return Err(ProvenanceError::Decode(
            "shorter than its schema tag".into(),
        ));
    };
    let found = u32::from_le_bytes(*head);
    if found != SCHEMA {
        return Err(ProvenanceError::Schema { found });
    }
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
            let mut bytes = SCHEMA.to_le_bytes().to_vec();
            bytes.extend([fill; 64]);
            assert!(matches!(decode(&bytes), Err(ProvenanceError::Decode(_))));
        }
        let mut huge = SCHEMA.to_le_bytes().to_vec();
        huge.extend((u64::MAX / 2).to_le_bytes());
        huge.extend([0u8; 8]);
        assert!(decode(&huge).is_err());
        assert!(decode(&[]).is_err());
    }

    /// A provenance of another schema is named as such.
    #[test]
    fn other_schema_is_reported() {
        let mut bytes = (SCHEMA + 1).to_le_bytes().to_vec();
        bytes.extend([0u8; 32]);
        match decode(&bytes) {
            Err(ProvenanceError::Schema { found }) => assert_eq!(found, SCHEMA + 1),
            other => panic!("{other:?}"),
        }
    }
}
