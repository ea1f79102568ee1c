//! The table's content hash: BLAKE3 over the whole file with the 32 bytes of
//! the hash field (offsets 32..64 of the preamble) taken as zero.
//!
//! Why it is built this way: a file cannot contain the hash of itself, so the
//! field is zeroed for hashing; this still covers every other byte (magic,
//! version, directory, padding, all sections), so any change anywhere, the
//! stored hash included, is detected. It is computed by streaming three
//! pieces into one hasher, so it needs neither std nor a copy of the file.
//! The same function serves the writer (which fills the field) and the
//! reader (which checks it), so there is one definition.

use crate::table::{HASH_LEN, HASH_OFFSET};

/// BLAKE3 of `bytes` with the hash field zeroed. Total: a slice shorter than
/// the preamble is hashed with whatever part of the field it has zeroed.
pub fn content_hash(bytes: &[u8]) -> [u8; 32] {
    let field_start = HASH_OFFSET.min(bytes.len());
    let field_end = (HASH_OFFSET + HASH_LEN).min(bytes.len());
    let zeros = [0u8; HASH_LEN];
    let mut hasher = blake3::Hasher::new();
    hasher.update(&bytes[..field_start]);
    hasher.update(&zeros[..field_end - field_start]);
    hasher.update(&bytes[field_end..]);
    *hasher.finalize().as_bytes()
}

/// Lower-case hexadecimal of a hash (64 ASCII bytes).
pub fn to_hex(hash: &[u8; 32]) -> [u8; 64] {
    const DIGITS: &[u8; 16] = b"0123456789abcdef";
    let mut out = [0u8; 64];
    for (i, &b) in hash.iter().enumerate() {
        out[2 * i] = DIGITS[(b >> 4) as usize];
        out[2 * i + 1] = DIGITS[(b & 15) as usize];
    }
    out
}

/// The first 16 hex digits of a hash, as used in table file names
/// (`<name>-<16 hex>.shield`).
pub fn hex16(hash: &[u8; 32]) -> [u8; 16] {
    let full = to_hex(hash);
    let mut out = [0u8; 16];
    out.copy_from_slice(&full[..16]);
    out
}
