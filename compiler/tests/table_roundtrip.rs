//! The table writer against the runtime reader: every field round-trips,
//! encoding is deterministic, inconsistent input is refused, every
//! truncation and every bit flip is rejected (by `from_bytes` or the hash),
//! hostile edits with a recomputed hash never make the reader or the query
//! panic, and `write_atomic` writes, dedups and replaces files as documented.

use std::collections::BTreeSet;

use forshield_runtime::hash::content_hash;
use forshield_runtime::table::{self as format, Table};
use forshield_runtime::{shield, EnvModel, FlightStatus, Obs, Phase, Scratch, TableFile, Tank};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use shieldc::flight::{Flight, Status, Unverified, Window};
use shieldc::table::{self, EncodeError, TableGeometry};

fn geometry(rows: u32, cols: u32) -> TableGeometry {
    TableGeometry {
        rows,
        cols,
        cell_size: 10.0,
        altitude: 10.0,
        radius: 0.5,
        guard_xy: 1.0,
        guard_z: 0.5,
        guard_v: 0.5,
        guard_att: 0.1,
        guard_psi: 0.1,
        z_min: 5.0,
        z_max: 15.0,
        settle_max: 10.0,
    }
}

/// A synthetic flight: a straight path with a random blob per window, some
/// windows overlapping, cells deliberately unsorted and duplicated (the
/// writer canonicalises them), some flights unverified.
fn synthetic_flight(rng: &mut ChaCha8Rng, d: (i32, i32)) -> Flight {
    let dist = ((d.0 * d.0 + d.1 * d.1) as f64).sqrt();
    let duration = 2.0 + 1.3 * dist + rng.random_range(0.0..0.5);
    let t_end = duration + rng.random_range(0.0..2.0);
    let status = match rng.random_range(0..20) {
        0 => Status::Unverified(Unverified::NotSettled),
        1 => Status::Unverified(Unverified::Altitude),
        2 => Status::Unverified(Unverified::Diverged),
        _ => Status::Verified,
    };
    let k = rng.random_range(1..=6usize);
    let mut cuts: Vec<f64> = (0..k - 1).map(|_| rng.random_range(0.0..t_end)).collect();
    cuts.sort_by(f64::total_cmp);
    let mut bounds = vec![0.0];
    bounds.extend(cuts);
    bounds.push(t_end);
    let mut windows = Vec::new();
    for j in 0..k {
        let s = (bounds[j] + bounds[j + 1]) / 2.0 / t_end;
        let (pr, pc) = (
            (s * d.0 as f64).round() as i32,
            (s * d.1 as f64).round() as i32,
        );
        let mut cells = vec![[pr, pc]];
        for _ in 0..rng.random_range(0..5) {
            cells.push([pr + rng.random_range(-1..=1), pc + rng.random_range(-1..=1)]);
        }
        if j == k - 1 {
            cells.push([d.0, d.1]);
        }
        cells.reverse();
        windows.push(Window {
            t0: bounds[j],
            t1: bounds[j + 1],
            cells,
        });
    }
    Flight {
        d: [d.0, d.1],
        duration,
        status,
        t_end,
        steps: Vec::new(),
        windows,
    }
}

fn synthetic_flights(rng: &mut ChaCha8Rng, rows: u32, cols: u32) -> Vec<Flight> {
    (0..format::flight_count_for(rows, cols) as usize)
        .map(|i| synthetic_flight(rng, format::displacement_at(rows, cols, i).unwrap()))
        .collect()
}

fn sorted_cells(w: &Window) -> Vec<(i32, i32)> {
    let set: BTreeSet<(i32, i32)> = w.cells.iter().map(|c| (c[0], c[1])).collect();
    set.into_iter().collect()
}

#[test]
fn fields_round_trip() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for (rows, cols) in [(1, 1), (3, 3), (4, 4), (2, 5)] {
        let geo = geometry(rows, cols);
        let flights = synthetic_flights(&mut rng, rows, cols);
        let bytes = table::encode(
            "grid-test_1.0",
            &geo,
            &flights,
            b"provenance!",
            b"\x28\xb5\x2f\xfdarchive",
        );
        assert_eq!(bytes.len() % 8, 0);
        let t = Table::from_bytes(&bytes).unwrap();
        t.verify_hash().unwrap();
        assert_eq!(t.name(), "grid-test_1.0");
        assert_eq!(t.geometry(), geo);
        assert_eq!(t.format_version(), 1);
        assert_eq!(t.provenance_bytes(), b"provenance!");
        assert_eq!(t.archive_bytes(), b"\x28\xb5\x2f\xfdarchive");
        assert_eq!(t.flight_count(), flights.len());
        assert_eq!(t.stored_hash(), content_hash(&bytes));
        let max_t_end = flights
            .iter()
            .filter(|f| f.verified())
            .map(|f| f.t_end)
            .fold(0.0, f64::max);
        assert_eq!(t.max_t_end(), max_t_end);
        for f in &flights {
            let v = t.flight(f.d[0], f.d[1]).unwrap();
            assert_eq!(v.d(), (f.d[0], f.d[1]));
            assert_eq!(v.status().code(), table::status_code(f.status));
            assert_eq!(v.verified(), f.verified());
            assert_eq!(v.duration(), f.duration);
            assert_eq!(v.t_end(), f.t_end);
            assert_eq!(v.window_count() as usize, f.windows.len());
            let mut union = BTreeSet::new();
            for (w, wv) in f.windows.iter().zip(v.windows()) {
                assert_eq!(wv.t0(), w.t0);
                assert_eq!(wv.t1(), w.t1);
                let cells: Vec<(i32, i32)> = wv.cells().iter().collect();
                assert_eq!(cells, sorted_cells(w));
                union.extend(cells);
            }
            let u: Vec<(i32, i32)> = v.union_cells().iter().collect();
            assert_eq!(u, union.iter().copied().collect::<Vec<_>>());
            for span in v.union_cells().spans() {
                let holds = |w: &Window| w.cells.iter().any(|c| (c[0], c[1]) == span.d);
                let first = f.windows.iter().position(holds).unwrap() as u32;
                let last = f.windows.iter().rposition(holds).unwrap() as u32;
                assert_eq!((span.first_window, span.last_window), (first, last));
            }
            let b = v.bbox();
            if let (Some(min_r), Some(max_r)) = (
                union.iter().map(|c| c.0).min(),
                union.iter().map(|c| c.0).max(),
            ) {
                assert_eq!((b.dr_min, b.dr_max), (min_r, max_r));
                assert_eq!(b.dc_min, union.iter().map(|c| c.1).min().unwrap());
                assert_eq!(b.dc_max, union.iter().map(|c| c.1).max().unwrap());
            }
        }
        assert!(t.flight(rows as i32, 0).is_none());
        assert!(t.flight(0, -(cols as i32)).is_none());
    }
    assert_eq!(table::status_code(Status::Verified), 0);
    assert_eq!(
        FlightStatus::from_code(table::status_code(Status::Unverified(Unverified::Diverged))),
        Some(FlightStatus::Diverged)
    );
}

#[test]
fn encoding_is_deterministic_and_canonical() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let geo = geometry(4, 4);
    let flights = synthetic_flights(&mut rng, 4, 4);
    let a = table::encode("grid4x4", &geo, &flights, b"p", b"a");
    let b = table::encode("grid4x4", &geo, &flights, b"p", b"a");
    assert_eq!(a, b);
    // Order of delivery does not matter.
    let mut shuffled = flights.clone();
    shuffled.reverse();
    shuffled.swap(3, 17);
    assert_eq!(table::encode("grid4x4", &geo, &shuffled, b"p", b"a"), a);
    // Cell order and duplicates inside a window do not matter.
    let mut messy = flights.clone();
    for f in &mut messy {
        for w in &mut f.windows {
            let dup = w.cells.clone();
            w.cells.extend(dup);
            w.cells.reverse();
        }
    }
    assert_eq!(table::encode("grid4x4", &geo, &messy, b"p", b"a"), a);
    // Anything else changes the bytes, and the hash.
    let other = table::encode("grid4x4", &geo, &flights, b"q", b"a");
    assert_ne!(other, a);
    assert_ne!(other[32..64], a[32..64]);
}

#[test]
fn inconsistent_input_is_refused() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let geo = geometry(3, 3);
    let flights = synthetic_flights(&mut rng, 3, 3);
    let enc = |fl: &[Flight]| table::try_encode("g", &geo, fl, b"", b"");
    assert!(enc(&flights).is_ok());
    assert!(matches!(
        table::try_encode("", &geo, &flights, b"", b""),
        Err(EncodeError::Name(_))
    ));
    assert!(matches!(
        table::try_encode("a/b", &geo, &flights, b"", b""),
        Err(EncodeError::Name(_))
    ));
    assert!(matches!(
        table::try_encode(".hidden", &geo, &flights, b"", b""),
        Err(EncodeError::Name(_))
    ));
    let mut bad_geo = geo;
    bad_geo.rows = 0;
    assert!(matches!(
        table::try_encode("g", &bad_geo, &flights, b"", b""),
        Err(EncodeError::Geometry(_))
    ));
    let mut bad_geo = geo;
    bad_geo.cell_size = f64::NAN;
    assert!(matches!(
        table::try_encode("g", &bad_geo, &flights, b"", b""),
        Err(EncodeError::Geometry(_))
    ));
    assert!(matches!(enc(&flights[1..]), Err(EncodeError::Missing(..))));
    let mut dup = flights.clone();
    dup.push(flights[0].clone());
    assert!(matches!(enc(&dup), Err(EncodeError::Duplicate(..))));
    let mut out = flights.clone();
    out[0].d = [3, 0];
    assert!(matches!(enc(&out), Err(EncodeError::Outside(3, 0))));
    let mut far = flights.clone();
    far[0].windows[0].cells.push([40_000, 0]);
    assert!(matches!(enc(&far), Err(EncodeError::CellRange(..))));
    // Footprint problems are the runtime's to judge.
    let vi = flights.iter().position(|f| f.verified()).unwrap();
    let mut gap = flights.clone();
    let t_end = gap[vi].t_end;
    gap[vi].windows = vec![
        Window {
            t0: 0.0,
            t1: 0.1,
            cells: vec![[0, 0]],
        },
        Window {
            t0: 0.2,
            t1: t_end,
            cells: vec![[0, 0]],
        },
    ];
    assert!(
        matches!(enc(&gap), Err(EncodeError::Rejected(_))),
        "{:?}",
        enc(&gap).err()
    );
    let mut late = flights.clone();
    late[vi].windows.last_mut().unwrap().t1 = late[vi].t_end + 1.0;
    assert!(matches!(enc(&late), Err(EncodeError::Rejected(_))));
    let mut nan = flights.clone();
    nan[vi].duration = f64::NAN;
    assert!(matches!(enc(&nan), Err(EncodeError::Rejected(_))));
    let mut empty = flights.clone();
    empty[vi].windows.clear();
    assert!(matches!(enc(&empty), Err(EncodeError::Rejected(_))));
    let mut unsorted = flights.clone();
    if unsorted[vi].windows.len() > 1 {
        unsorted[vi].windows.swap(0, 1);
        assert!(matches!(enc(&unsorted), Err(EncodeError::Rejected(_))));
    }
    // An unverified flight may have no footprint at all.
    let ui = flights.iter().position(|f| !f.verified()).unwrap_or(0);
    let mut bare = flights.clone();
    bare[ui].status = Status::Unverified(Unverified::Diverged);
    bare[ui].windows.clear();
    assert!(enc(&bare).is_ok());
}

fn sample_table() -> Vec<u8> {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let flights = synthetic_flights(&mut rng, 3, 3);
    table::encode(
        "sample",
        &geometry(3, 3),
        &flights,
        b"spec bytes",
        b"archive bytes",
    )
}

#[test]
fn every_truncation_is_rejected() {
    let bytes = sample_table();
    for len in 0..bytes.len() {
        let cut = &bytes[..len];
        assert!(
            Table::from_bytes(cut).is_err(),
            "prefix of {len} bytes accepted"
        );
        // Even with the recorded length (and hash) patched to match.
        if len >= format::PREAMBLE_LEN {
            let mut patched = cut.to_vec();
            patched[format::OFF_FILE_LEN..format::OFF_FILE_LEN + 8]
                .copy_from_slice(&(len as u64).to_le_bytes());
            let h = content_hash(&patched);
            patched[32..64].copy_from_slice(&h);
            assert!(
                Table::from_bytes(&patched).is_err(),
                "patched prefix of {len} bytes accepted"
            );
        }
    }
    // Extending is rejected too.
    let mut longer = bytes.clone();
    longer.extend_from_slice(&[0; 8]);
    assert!(Table::from_bytes(&longer).is_err());
}

/// Runs queries on a table that validated, to prove lookups cannot panic.
fn exercise(t: &Table<'_>, rng: &mut ChaCha8Rng) {
    let kernel = [0, 0, 0, 1, 4, 0, 0, 0, 0];
    let model = EnvModel::new(&kernel, 3, 4, 3.0, (1 << 7) | (1 << 4)).unwrap();
    let (rows, cols) = (t.rows(), t.cols());
    let rc = (rows * cols) as usize;
    let need = Scratch::required_len(t, &model);
    if need > 1 << 24 {
        return;
    }
    let mut buf = vec![0u8; need];
    let grid: Vec<u8> = (0..rc).map(|_| rng.random_range(1..=8)).collect();
    let mut mask = vec![false; rc];
    for phase in [Phase::Unknown, Phase::Known(1.5)] {
        let obs = Obs {
            cell: (rng.random_range(0..rows), rng.random_range(0..cols)),
            tank: Tank::Empty,
            phase,
        };
        let goal = (rng.random_range(0..rows), rng.random_range(0..cols));
        let _ = shield::check(
            t,
            &model,
            &grid,
            rows,
            cols,
            obs,
            goal,
            &mut Scratch::new(&mut buf),
        )
        .unwrap();
        let _ = shield::safe_goals(
            t,
            &model,
            &grid,
            rows,
            cols,
            obs,
            &mut mask,
            &mut Scratch::new(&mut buf),
        )
        .unwrap();
    }
    for f in t.flights() {
        let _ = (
            f.d(),
            f.status(),
            f.duration(),
            f.t_end(),
            f.bbox(),
            f.union_cells().iter().count(),
        );
        for w in f.windows() {
            let _ = (w.t0(), w.t1(), w.cells().iter().count());
        }
    }
}

#[test]
fn bit_flips_are_rejected() {
    let bytes = sample_table();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let nbits = bytes.len() * 8;
    let mut structural = 0;
    let mut by_hash = 0;
    let mut flips: Vec<usize> = (0..12_000).map(|_| rng.random_range(0..nbits)).collect();
    // Every bit of the preamble, directory and header, exhaustively.
    flips.extend(0..(format::DIRECTORY_END + format::header::LEN) * 8);
    for &bit in &flips {
        let mut m = bytes.clone();
        m[bit / 8] ^= 1 << (bit % 8);
        match Table::from_bytes(&m) {
            Err(_) => structural += 1,
            Ok(t) => {
                assert_eq!(
                    t.verify_hash(),
                    Err(format::TableError::HashMismatch),
                    "bit {bit} undetected"
                );
                by_hash += 1;
                // Hash check skipped: still no panic anywhere.
                exercise(&t, &mut rng);
            }
        }
        assert!(Table::from_bytes_verified(&m).is_err());
    }
    println!(
        "{} flips: {structural} structural, {by_hash} by hash",
        flips.len()
    );
    assert!(flips.len() >= 10_000);
    assert!(structural > 0 && by_hash > 0);
}

#[test]
fn hostile_edits_with_valid_hash_never_panic() {
    let bytes = sample_table();
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let interesting: [u64; 12] = [
        0,
        1,
        2,
        7,
        8,
        0xFF,
        0x7FFF,
        0x8000,
        0xFFFF,
        0x7FFF_FFFF,
        0xFFFF_FFFF,
        u64::MAX,
    ];
    let mut accepted = 0;
    for i in 0..20_000 {
        let mut m = bytes.clone();
        for _ in 0..rng.random_range(1..=3) {
            let width = [1usize, 2, 4, 8][rng.random_range(0..4)];
            let at = rng.random_range(0..m.len() - width + 1) & !(width - 1);
            let v = if rng.random_bool(0.7) {
                interesting[rng.random_range(0..interesting.len())]
            } else {
                rng.random()
            };
            m[at..at + width].copy_from_slice(&v.to_le_bytes()[..width]);
        }
        if i % 4 == 0 {
            // Random truncation or extension too.
            let len = rng.random_range(0..m.len() + 16);
            m.resize(len, 0);
            if len >= format::PREAMBLE_LEN {
                m[format::OFF_FILE_LEN..format::OFF_FILE_LEN + 8]
                    .copy_from_slice(&(len as u64).to_le_bytes());
            }
        }
        if m.len() >= 64 {
            let h = content_hash(&m);
            m[32..64].copy_from_slice(&h);
        }
        if let Ok(t) = Table::from_bytes_verified(&m) {
            accepted += 1;
            exercise(&t, &mut rng);
        }
    }
    println!("{accepted} hostile edits accepted (and queried without panic)");
}

#[test]
fn write_atomic_writes_dedups_and_replaces() {
    let dir = std::env::temp_dir().join(format!("forshield-table-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let bytes = sample_table();
    let (path, existed) = table::write_atomic(&dir, "sample", &bytes).unwrap();
    assert!(!existed);
    let t = Table::from_bytes(&bytes).unwrap();
    let hex: String = forshield_runtime::hash::to_hex(&content_hash(&bytes))
        .iter()
        .map(|&b| b as char)
        .collect();
    assert_eq!(path, dir.join(format!("sample-{}.shield", &hex[..16])));
    assert_eq!(
        path.file_name().unwrap().to_str().unwrap(),
        table::file_name(&t)
    );
    assert_eq!(std::fs::read(&path).unwrap(), bytes);
    let before = std::fs::metadata(&path).unwrap().modified().unwrap();
    let (path2, existed) = table::write_atomic(&dir, "sample", &bytes).unwrap();
    assert_eq!(path2, path);
    assert!(existed);
    assert_eq!(
        std::fs::metadata(&path).unwrap().modified().unwrap(),
        before
    );
    // Opened through the runtime: mapped and read.
    let f = TableFile::open(&path).unwrap();
    assert!(f.is_mapped());
    assert_eq!(f.table().name(), "sample");
    assert_eq!(f.bytes(), &bytes[..]);
    let r = TableFile::read(&path).unwrap();
    assert_eq!(r.table().flight_count(), t.flight_count());
    drop(f);
    // A damaged copy under the final name is replaced.
    let mut damaged = bytes.clone();
    damaged[300] ^= 4;
    std::fs::write(&path, &damaged).unwrap();
    assert!(TableFile::open(&path).is_err());
    let (_, existed) = table::write_atomic(&dir, "sample", &bytes).unwrap();
    assert!(!existed);
    assert_eq!(std::fs::read(&path).unwrap(), bytes);
    // Refusals: wrong name, invalid bytes.
    assert!(table::write_atomic(&dir, "other", &bytes).is_err());
    assert!(table::write_atomic(&dir, "sample", &damaged).is_err());
    assert!(table::write_atomic(&dir, "../x", &bytes).is_err());
    // No temporary files left behind.
    let names: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    assert_eq!(names, vec![table::file_name(&t)]);
    // Opening garbage and empty files fails cleanly.
    let empty = dir.join("empty.shield");
    std::fs::write(&empty, b"").unwrap();
    assert!(TableFile::open(&empty).is_err());
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Builds of the same spec into the same fresh directory at the same time
/// (cargo runs test binaries side by side, and the learner's tests build
/// the default table on first use) all succeed and agree: each writes its
/// index record through a temporary file of its own. (With one temporary
/// name for all, a build found its file renamed away by another and
/// failed: seen once in CI.)
#[test]
fn concurrent_builds_of_one_spec_all_succeed() {
    use shieldc::build;
    use shieldc::compile::CompileConfig;
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/grid4x4.toml");
    let spec = shieldc::spec::load_spec(&path).unwrap();
    for round in 0..1 {
        let dir =
            std::env::temp_dir().join(format!("shieldc-concurrent-{}-{round}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let barrier = std::sync::Barrier::new(6);
        let built: Vec<_> = std::thread::scope(|s| {
            let hs: Vec<_> = (0..6)
                .map(|_| {
                    s.spawn(|| {
                        barrier.wait();
                        build::build(&spec, &CompileConfig::default(), &dir, &|| {})
                    })
                })
                .collect();
            hs.into_iter().map(|h| h.join().unwrap()).collect()
        });
        let built: Vec<_> = built
            .into_iter()
            .map(|b| b.unwrap_or_else(|e| panic!("round {round}: {e}")))
            .collect();
        assert!(built
            .iter()
            .all(|b| b.path == built[0].path && b.hash == built[0].hash));
        // The index names the table: the next build computes nothing.
        let again = build::build(&spec, &CompileConfig::default(), &dir, &|| {}).unwrap();
        assert!(again.existed && again.path == built[0].path);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
