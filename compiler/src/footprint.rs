//! From a tube to the cells the drone's disc may touch, per time window.
//!
//! The runtime never sees the 9-D tube: it sees, for each window `[t0, t1]`,
//! the set of cells (offsets from the start cell) that the disc of radius
//! `radius` around any enclosed (x, y) position may overlap. A cell is listed
//! if the closed disc can meet the closed cell square, so the list is a
//! superset of the truth: for a position box `P` and a cell square `C`, the
//! disc around some point of `P` meets `C` iff `dist(P, C) <= radius`, and
//! `dist` between two axis-parallel boxes is `hypot(gap_x, gap_y)`.
//! Rounding is handled by a relative slack of `1e-9` of the cell size,
//! always in the direction of listing more cells.

use crate::flight::{TubeStep, Window};

/// Footprint parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FootprintConfig {
    pub cell_size: f64,
    pub radius: f64,
    /// Longest window (s). Windows are unions of consecutive tube steps.
    pub max_window: f64,
}

/// Cells `(dr, dc)` whose closed square the disc around the closed position
/// box `[x0, x1] × [y0, y1]` (relative to the start cell's centre) can meet.
pub fn cells_of_box(cfg: &FootprintConfig, x: (f64, f64), y: (f64, f64)) -> Vec<[i32; 2]> {
    let l = cfg.cell_size;
    let slack = 1e-9 * l;
    let r = cfg.radius + slack;
    // Cell dc spans [(dc - 0.5) L, (dc + 0.5) L] in relative x.
    let dc_lo = ((x.0 - r) / l - 0.5).ceil() as i64 - 1;
    let dc_hi = ((x.1 + r) / l + 0.5).floor() as i64 + 1;
    let dr_lo = ((y.0 - r) / l - 0.5).ceil() as i64 - 1;
    let dr_hi = ((y.1 + r) / l + 0.5).floor() as i64 + 1;
    let mut out = Vec::new();
    for dr in dr_lo..=dr_hi {
        let (cy0, cy1) = ((dr as f64 - 0.5) * l, (dr as f64 + 0.5) * l);
        let gy = gap(y, (cy0, cy1));
        for dc in dc_lo..=dc_hi {
            let (cx0, cx1) = ((dc as f64 - 0.5) * l, (dc as f64 + 0.5) * l);
            let gx = gap(x, (cx0, cx1));
            // Compare squared distance with squared radius, both padded.
            let d2 = (gx - slack).max(0.0).powi(2) + (gy - slack).max(0.0).powi(2);
            if d2 <= r * r * (1.0 + 1e-9) {
                out.push([dr as i32, dc as i32]);
            }
        }
    }
    out
}

/// Distance between two closed intervals (0 if they overlap).
fn gap(a: (f64, f64), b: (f64, f64)) -> f64 {
    if a.1 < b.0 {
        b.0 - a.1
    } else if b.1 < a.0 {
        a.0 - b.1
    } else {
        0.0
    }
}

/// Groups the tube's steps into windows of at most `max_window` seconds
/// (a window always holds at least one step) and lists their cells.
pub fn windows(cfg: &FootprintConfig, steps: &[TubeStep]) -> Vec<Window> {
    let mut out: Vec<Window> = Vec::new();
    let mut i = 0;
    while i < steps.len() {
        let t0 = steps[i].t0;
        let mut x = (steps[i].lo[0], steps[i].hi[0]);
        let mut y = (steps[i].lo[1], steps[i].hi[1]);
        let mut j = i + 1;
        while j < steps.len() && steps[j].t1 - t0 <= cfg.max_window {
            x = (x.0.min(steps[j].lo[0]), x.1.max(steps[j].hi[0]));
            y = (y.0.min(steps[j].lo[1]), y.1.max(steps[j].hi[1]));
            j += 1;
        }
        let t1 = steps[j - 1].t1;
        let mut cells = cells_of_box(cfg, x, y);
        cells.sort();
        cells.dedup();
        out.push(Window { t0, t1, cells });
        i = j;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn disc_in_centre_touches_only_its_cell() {
        let cfg = FootprintConfig {
            cell_size: 10.0,
            radius: 0.5,
            max_window: 0.25,
        };
        assert_eq!(cells_of_box(&cfg, (-1.0, 1.0), (-1.0, 1.0)), vec![[0, 0]]);
        // Reaching 0.2 m from the right edge with a 0.5 m disc: two cells.
        assert_eq!(
            cells_of_box(&cfg, (4.0, 4.8), (-1.0, 1.0)),
            vec![[0, 0], [0, 1]]
        );
        // Near a corner but outside the rounded corner: no diagonal cell.
        let c = cells_of_box(&cfg, (4.6, 4.6), (4.6, 4.6));
        assert!(c.contains(&[0, 1]) && c.contains(&[1, 0]));
        assert!(!c.contains(&[1, 1]), "{c:?}");
        let c = cells_of_box(&cfg, (4.7, 4.7), (4.7, 4.7));
        assert!(c.contains(&[1, 1]));
    }
}
