//! Global route planning: 8-connected A* with the octile heuristic on an inflated grid,
//! followed by line-of-sight shortcutting so the result is a short polyline rather than a
//! staircase of cells.

use crate::grid::OccupancyGrid;
use crate::path::Path;
use std::cmp::Reverse;
use std::collections::BinaryHeap;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    #[error("start ({0:.2}, {1:.2}) m is outside the map")]
    StartOutside(f64, f64),
    #[error("goal ({0:.2}, {1:.2}) m is outside the map")]
    GoalOutside(f64, f64),
    #[error("start ({0:.2}, {1:.2}) m is occupied in the inflated map")]
    StartOccupied(f64, f64),
    #[error("goal ({0:.2}, {1:.2}) m is occupied in the inflated map")]
    GoalOccupied(f64, f64),
    #[error("no path from start to goal")]
    NoPath,
}

const SQRT2: f32 = std::f32::consts::SQRT_2;

fn octile(dc: i64, dr: i64) -> f32 {
    let (a, b) = (dc.unsigned_abs() as f32, dr.unsigned_abs() as f32);
    let (lo, hi) = if a < b { (a, b) } else { (b, a) };
    hi + (SQRT2 - 1.0) * lo
}

/// Plans on a grid already inflated by the robot radius. The path starts at `start_m` and
/// ends at `goal_m` exactly; interior points are cell centres.
pub fn plan(
    inflated: &OccupancyGrid,
    start_m: [f64; 2],
    goal_m: [f64; 2],
) -> Result<Path, PlanError> {
    let (sc, sr) = inflated
        .world_to_cell(start_m[0], start_m[1])
        .ok_or(PlanError::StartOutside(start_m[0], start_m[1]))?;
    let (gc, gr) = inflated
        .world_to_cell(goal_m[0], goal_m[1])
        .ok_or(PlanError::GoalOutside(goal_m[0], goal_m[1]))?;
    let w = inflated.width;
    let start = inflated.index(sc, sr);
    let goal = inflated.index(gc, gr);
    if inflated.occupied[start] {
        return Err(PlanError::StartOccupied(start_m[0], start_m[1]));
    }
    if inflated.occupied[goal] {
        return Err(PlanError::GoalOccupied(goal_m[0], goal_m[1]));
    }

    let n = inflated.occupied.len();
    let mut g = vec![f32::INFINITY; n];
    let mut parent = vec![u32::MAX; n];
    let mut closed = vec![false; n];
    // f32 bits of a non-negative float order like the float, so the heap key is an integer.
    let mut open: BinaryHeap<Reverse<(u32, u32)>> = BinaryHeap::new();
    let h = |i: usize| octile((i % w) as i64 - gc as i64, (i / w) as i64 - gr as i64);
    g[start] = 0.0;
    open.push(Reverse((h(start).to_bits(), start as u32)));
    const NEIGHBOURS: [(i64, i64, f32); 8] = [
        (1, 0, 1.0),
        (-1, 0, 1.0),
        (0, 1, 1.0),
        (0, -1, 1.0),
        (1, 1, SQRT2),
        (1, -1, SQRT2),
        (-1, 1, SQRT2),
        (-1, -1, SQRT2),
    ];
    let mut found = false;
    while let Some(Reverse((_, cur))) = open.pop() {
        let cur = cur as usize;
        if closed[cur] {
            continue;
        }
        if cur == goal {
            found = true;
            break;
        }
        closed[cur] = true;
        let (c, r) = ((cur % w) as i64, (cur / w) as i64);
        for &(dc, dr, cost) in &NEIGHBOURS {
            let (nc, nr) = (c + dc, r + dr);
            if inflated.cell_occupied(nc, nr) {
                continue;
            }
            // No corner cutting: a diagonal step needs both side cells free.
            if dc != 0
                && dr != 0
                && (inflated.cell_occupied(c + dc, r) || inflated.cell_occupied(c, r + dr))
            {
                continue;
            }
            let ni = nr as usize * w + nc as usize;
            if closed[ni] {
                continue;
            }
            let ng = g[cur] + cost;
            if ng < g[ni] {
                g[ni] = ng;
                parent[ni] = cur as u32;
                open.push(Reverse(((ng + h(ni)).to_bits(), ni as u32)));
            }
        }
    }
    if !found {
        return Err(PlanError::NoPath);
    }

    let mut cells = vec![goal];
    let mut cur = goal;
    while cur != start {
        cur = parent[cur] as usize;
        cells.push(cur);
    }
    cells.reverse();
    let mut raw: Vec<[f64; 2]> = cells
        .iter()
        .map(|&i| inflated.cell_to_world(i % w, i / w))
        .collect();
    raw[0] = start_m;
    let last = raw.len() - 1;
    raw[last] = goal_m;
    Ok(Path::new(shortcut(inflated, &raw)))
}

/// Greedy line-of-sight smoothing: from each kept point, skip ahead while the straight
/// segment stays in free inflated cells.
fn shortcut(inflated: &OccupancyGrid, raw: &[[f64; 2]]) -> Vec<[f64; 2]> {
    if raw.len() <= 2 {
        return raw.to_vec();
    }
    let mut out = vec![raw[0]];
    let mut anchor = 0;
    let mut j = 1;
    while j < raw.len() {
        if j + 1 < raw.len() && inflated.segment_free(raw[anchor], raw[j + 1]) {
            j += 1;
            continue;
        }
        out.push(raw[j]);
        anchor = j;
        j += 1;
    }
    out
}
