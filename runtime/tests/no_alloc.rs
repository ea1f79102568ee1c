//! Proves that `check`, `safe_goals`, `en`, `from_bytes` and `verify_hash`
//! never allocate: a counting global allocator (this test binary is std; the
//! crate is no_std) counts allocations made by this thread while the queries
//! run, over many random queries.

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use forshield_runtime::{env, shield, EnvModel, Obs, Phase, Scratch, Shield, Table, Tank};
use rand::{Rng, SeedableRng};

struct Counting;

thread_local! {
    static ALLOCS: Cell<usize> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocs() -> usize {
    ALLOCS.with(|c| c.get())
}

#[test]
fn queries_do_not_allocate() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(99);
    for (rows, cols) in [(4u32, 4u32), (8, 8), (5, 3)] {
        let flights = common::random_flights(&mut rng, rows, cols);
        let bytes = common::build(
            "na",
            &common::geometry(rows, cols),
            &flights,
            b"prov",
            b"arch",
        );
        let rc = (rows * cols) as usize;
        let models: Vec<common::RefModel> =
            (0..20).map(|_| common::random_model(&mut rng)).collect();
        let grids: Vec<Vec<u8>> = (0..20).map(|_| common::random_grid(&mut rng, rc)).collect();
        let mut buf = vec![0u8; 1 << 16];
        let mut mask = vec![false; rc];
        let mut dst = vec![0u8; rc];
        let phases = [Phase::Unknown, Phase::Known(0.0), Phase::Known(0.7)];
        type Query = (usize, usize, (u32, u32), (u32, u32), usize);
        let queries: Vec<Query> = (0..2000)
            .map(|_| {
                (
                    rng.random_range(0..models.len()),
                    rng.random_range(0..grids.len()),
                    (rng.random_range(0..rows), rng.random_range(0..cols)),
                    (rng.random_range(0..rows), rng.random_range(0..cols)),
                    rng.random_range(0..phases.len()),
                )
            })
            .collect();

        let before = allocs();
        let table = Table::from_bytes(&bytes).unwrap();
        table.verify_hash().unwrap();
        let mut answered = 0usize;
        for &(mi, gi, cell, goal, pi) in &queries {
            let m = &models[mi];
            let model = EnvModel::new(&m.kernel, m.side as u32, m.divisor, m.period, m.unsafe_mask)
                .unwrap();
            let obs = Obs {
                cell,
                tank: Tank::Full,
                phase: phases[pi],
            };
            let mut scratch = Scratch::new(&mut buf);
            let v = shield::check(
                &table,
                &model,
                &grids[gi],
                rows,
                cols,
                obs,
                goal,
                &mut scratch,
            )
            .unwrap();
            let shield = Shield::new(table, model);
            let n = shield
                .safe_goals(&grids[gi], rows, cols, obs, &mut mask, &mut scratch)
                .unwrap();
            let idx = (goal.0 * cols + goal.1) as usize;
            assert_eq!(mask[idx], v.is_safe());
            answered += n;
            env::en(&model, rows, cols, &grids[gi], &mut dst).unwrap();
        }
        let after = allocs();
        assert_eq!(
            after - before,
            0,
            "allocations during queries on {rows}x{cols}"
        );
        assert!(answered > 0);
    }
    // The counter works.
    let before = allocs();
    let v: Vec<u8> = Vec::with_capacity(10);
    drop(v);
    assert!(allocs() > before);
}
