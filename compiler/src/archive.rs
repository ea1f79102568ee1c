//! The tube archive: the full 9-D state enclosure per footprint window,
//! zstd-compressed. The runtime never reads it; `inspect`, `verify` and
//! `plot` do.
//!
//! One box per window (the hull of the tube steps the window spans) keeps the
//! archive proportional to the footprint rather than to the step count; the
//! boxes are stored as f64 so they are exactly the compiler's enclosures.
//!
//! Layout (before compression, little-endian): `u32` flight count; per flight
//! in table order: `u32` box count, then per box `t0, t1, lo[9], hi[9]` as f64.

use crate::flight::{Flight, TubeStep};

/// One archived box: the state enclosure over `[t0, t1]`.
pub type ArchivedBox = TubeStep;

#[derive(Debug, thiserror::Error)]
pub enum ArchiveError {
    #[error("tube archive does not decompress: {0}")]
    Zstd(String),
    #[error("tube archive is truncated or malformed")]
    Malformed,
}

/// Hulls of the tube steps over each footprint window of the flight.
pub fn window_boxes(f: &Flight) -> Vec<ArchivedBox> {
    let mut out = Vec::with_capacity(f.windows.len());
    let mut si = 0;
    for w in &f.windows {
        let mut lo = [f64::INFINITY; 9];
        let mut hi = [f64::NEG_INFINITY; 9];
        while si < f.steps.len() && f.steps[si].t1 <= w.t1 {
            let s = &f.steps[si];
            for i in 0..9 {
                lo[i] = lo[i].min(s.lo[i]);
                hi[i] = hi[i].max(s.hi[i]);
            }
            si += 1;
        }
        out.push(TubeStep {
            t0: w.t0,
            t1: w.t1,
            lo,
            hi,
        });
    }
    out
}

pub fn encode(flights: &[Flight]) -> Vec<u8> {
    let mut raw = Vec::new();
    raw.extend_from_slice(&(flights.len() as u32).to_le_bytes());
    for f in flights {
        let boxes = window_boxes(f);
        raw.extend_from_slice(&(boxes.len() as u32).to_le_bytes());
        for b in &boxes {
            for v in [b.t0, b.t1].iter().chain(b.lo.iter()).chain(b.hi.iter()) {
                raw.extend_from_slice(&v.to_le_bytes());
            }
        }
    }
    zstd::bulk::compress(&raw, 9).expect("zstd compresses")
}

/// Decodes the archive; `max_raw` bounds the decompressed size (a hostile
/// table must not make us allocate without bound).
pub fn decode(bytes: &[u8], max_raw: usize) -> Result<Vec<Vec<ArchivedBox>>, ArchiveError> {
    let raw =
        zstd::bulk::decompress(bytes, max_raw).map_err(|e| ArchiveError::Zstd(e.to_string()))?;
    let mut at = 0usize;
    let u32_at = |at: &mut usize| -> Result<u32, ArchiveError> {
        let b = raw.get(*at..*at + 4).ok_or(ArchiveError::Malformed)?;
        *at += 4;
        Ok(u32::from_le_bytes(b.try_into().unwrap()))
    };
    let n = u32_at(&mut at)? as usize;
    let mut out = Vec::with_capacity(n.min(1 << 20));
    for _ in 0..n {
        let m = u32_at(&mut at)? as usize;
        let need = m.checked_mul(20 * 8).ok_or(ArchiveError::Malformed)?;
        let chunk = raw
            .get(at..at.checked_add(need).ok_or(ArchiveError::Malformed)?)
            .ok_or(ArchiveError::Malformed)?;
        at += need;
        let mut boxes = Vec::with_capacity(m);
        for b in chunk.chunks_exact(160) {
            let v: Vec<f64> = b
                .chunks_exact(8)
                .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
                .collect();
            boxes.push(TubeStep {
                t0: v[0],
                t1: v[1],
                lo: core::array::from_fn(|i| v[2 + i]),
                hi: core::array::from_fn(|i| v[11 + i]),
            });
        }
        out.push(boxes);
    }
    if at != raw.len() {
        return Err(ArchiveError::Malformed);
    }
    Ok(out)
}

/// Decodes a table's archive, bounding the decompressed size by the table's
/// own counts (one box per window), so a hostile archive cannot make this
/// allocate without bound; checks it holds one box list per flight.
pub fn decode_table(
    table: &forshield_runtime::Table<'_>,
) -> Result<Vec<Vec<ArchivedBox>>, ArchiveError> {
    let max_raw = 4 + 4 * table.flight_count() + 160 * table.window_count() + 64;
    let all = decode(table.archive_bytes(), max_raw)?;
    if all.len() != table.flight_count() {
        return Err(ArchiveError::Malformed);
    }
    Ok(all)
}
