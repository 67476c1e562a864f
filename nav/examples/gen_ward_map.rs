//! Generates the ward map (`sim/maps/ward.pgm`, `ward.yaml`) and its semantic layer
//! (`ward_layout.yaml`) from rectangles, modelled on Fig. 4 of the paper: reception
//! entrance A by the doctor's office, a main lobby with static obstructions, a corridor with
//! fire doors and a nurse station alcove, and the cardiology patient ward B.
//!
//! The corridor's east end is tuned by a secant search so that the A* route from A to B on
//! the map inflated by the robot radius is 95 m, the route length the paper reports.
//!
//! Run: `cargo run -p ward-nav --example gen_ward_map [-- --ascii]`.

use std::f64::consts::FRAC_PI_2;
use ward_nav::{
    plan, BeaconSpec, BedSpec, DoorSpec, Lane, Layout, OccupancyGrid, Path, Rect, Zone, ZoneKind,
    DEFAULT_ROBOT_RADIUS_M,
};

const RES_M: f64 = 0.05;
/// Walls are drawn this thick around free space; beyond them the map is unknown.
const WALL_CELLS: usize = 4;
/// y of the north corridor's end, where the ward B wall starts.
const WARD_WALL_Y_M: f64 = 28.0;
const TARGET_ROUTE_M: f64 = 95.0;
const CORRIDOR_Y0_M: f64 = 9.0;
const CORRIDOR_Y1_M: f64 = 11.4;

fn r(x0: f64, y0: f64, x1: f64, y1: f64) -> Rect {
    Rect::new([x0, y0], [x1, y1])
}

struct Ward {
    /// Free (true) per cell, row 0 = lowest y.
    free: Vec<bool>,
    /// Cells of furniture and fittings, drawn black whatever their size.
    obstacle: Vec<bool>,
    grid: OccupancyGrid,
    layout: Layout,
}

/// Draws the ward with the corridor's east (outer) wall at `xc`.
fn build(xc: f64) -> Ward {
    let yn = WARD_WALL_Y_M;
    let width_m = xc + 0.7;
    let height_m = yn + 7.2 + 0.7;
    let (w, h) = (
        (width_m / RES_M).round() as usize,
        (height_m / RES_M).round() as usize,
    );
    let mut grid = OccupancyGrid::new_free(w, h, RES_M, [0.0, 0.0]);
    grid.occupied.iter_mut().for_each(|c| *c = true);

    let rooms = [
        r(1.0, 13.0, 5.0, 17.0),                   // reception entrance
        r(1.0, 17.2, 4.8, 21.8),                   // doctor's office
        r(2.0, 17.0, 3.2, 17.2),                   // office door gap
        r(5.0, 8.0, 25.0, 22.0),                   // main lobby
        r(25.0, CORRIDOR_Y0_M, xc, CORRIDOR_Y1_M), // corridor, east leg
        r(xc - 2.4, CORRIDOR_Y0_M, xc, yn),        // corridor, north leg
        r(45.0, CORRIDOR_Y1_M, 49.0, 14.0),        // nurse station alcove
        r(xc - 1.8, yn, xc - 0.6, yn + 0.2),       // ward B door gap
        r(xc - 12.0, yn + 0.2, xc, yn + 7.2),      // cardiology ward B
    ];
    for room in &rooms {
        grid.fill_rect(room.min_m, room.max_m, false);
    }
    let obstructions = [
        r(7.5, 12.5, 8.3, 18.0),   // reception desk, front
        r(7.5, 17.2, 10.5, 18.0),  // reception desk, side
        r(11.7, 11.2, 12.3, 11.8), // pillars
        r(11.7, 18.2, 12.3, 18.8),
        r(17.7, 11.2, 18.3, 11.8),
        r(17.7, 18.2, 18.3, 18.8),
        r(15.0, 10.6, 17.0, 11.1), // benches
        r(13.5, 15.5, 16.5, 16.0),
        r(19.5, 15.5, 22.5, 16.0),
        r(21.0, 8.0, 22.0, 9.0), // plant boxes
        r(21.0, 12.4, 22.0, 13.4),
        r(5.0, 21.0, 6.0, 22.0),
        r(45.5, 13.3, 48.5, 14.0),                 // nurse station desk
        r(xc - 1.7, yn + 5.2, xc - 0.7, yn + 7.2), // beds in ward B
        r(xc - 5.2, yn + 5.2, xc - 4.2, yn + 7.2),
        r(xc - 8.7, yn + 5.2, xc - 7.7, yn + 7.2),
    ];
    let mut marks = OccupancyGrid::new_free(w, h, RES_M, [0.0, 0.0]);
    for o in &obstructions {
        grid.fill_rect(o.min_m, o.max_m, true);
        marks.fill_rect(o.min_m, o.max_m, true);
    }
    let obstacle = marks.occupied;
    let free: Vec<bool> = grid.occupied.iter().map(|o| !o).collect();

    let zone = |name: &str, kind: ZoneKind, rect: Rect| {
        let (pref, lim, acc) = match kind {
            ZoneKind::Lobby => (0.6, 0.7, 0.5),
            ZoneKind::Corridor => (0.9, 1.0, 0.5),
            ZoneKind::Doorway => (0.35, 0.4, 0.3),
            ZoneKind::NurseStation => (0.45, 0.5, 0.5),
            ZoneKind::Ward => (0.3, 0.35, 0.3),
            ZoneKind::Entrance => (0.4, 0.5, 0.5),
        };
        Zone {
            name: name.into(),
            kind,
            rect,
            speed_limit_mps: lim,
            accel_limit_mps2: acc,
            preferred_speed_mps: pref,
        }
    };
    let zones = vec![
        zone("entrance_a", ZoneKind::Entrance, r(1.0, 13.0, 5.0, 17.0)),
        zone("lobby", ZoneKind::Lobby, r(5.0, 8.0, 25.0, 22.0)),
        zone(
            "corridor_east",
            ZoneKind::Corridor,
            r(25.0, CORRIDOR_Y0_M, xc, CORRIDOR_Y1_M),
        ),
        zone(
            "corridor_north",
            ZoneKind::Corridor,
            r(xc - 2.4, CORRIDOR_Y0_M, xc, yn),
        ),
        zone(
            "doorway_lobby",
            ZoneKind::Doorway,
            r(24.6, CORRIDOR_Y0_M, 26.6, CORRIDOR_Y1_M),
        ),
        zone(
            "doorway_fire",
            ZoneKind::Doorway,
            r(36.1, CORRIDOR_Y0_M, 38.1, CORRIDOR_Y1_M),
        ),
        zone(
            "nurse_station",
            ZoneKind::NurseStation,
            r(45.0, CORRIDOR_Y0_M, 49.0, 14.0),
        ),
        zone(
            "doorway_ward_b",
            ZoneKind::Doorway,
            r(xc - 2.4, yn - 1.0, xc, yn + 1.2),
        ),
        zone(
            "ward_b",
            ZoneKind::Ward,
            r(xc - 12.0, yn + 0.2, xc, yn + 7.2),
        ),
    ];
    let doors = vec![
        DoorSpec {
            id: "door_lobby".into(),
            rect: r(25.5, CORRIDOR_Y0_M, 25.7, CORRIDOR_Y1_M),
            auto_open_range_m: 2.0,
        },
        DoorSpec {
            id: "door_fire".into(),
            rect: r(37.0, CORRIDOR_Y0_M, 37.2, CORRIDOR_Y1_M),
            auto_open_range_m: 2.0,
        },
        DoorSpec {
            id: "door_ward_b".into(),
            rect: r(xc - 1.8, yn, xc - 0.6, yn + 0.2),
            auto_open_range_m: 1.5,
        },
    ];
    let beacon = |id: &str, x: f64, y: f64, dir: f64| BeaconSpec {
        id: id.into(),
        pos_m: [x, y],
        dir_rad: dir,
        max_range_m: 10.0,
        fov_rad: 0.35,
    };
    let beacons = vec![
        beacon("beacon_c1", 26.0, CORRIDOR_Y0_M + 0.1, 0.0),
        beacon("beacon_c2", 38.0, CORRIDOR_Y1_M - 0.1, 0.0),
        beacon("beacon_c3", 47.0, CORRIDOR_Y0_M + 0.1, 0.0),
        beacon("beacon_c4", 57.0, CORRIDOR_Y1_M - 0.1, 0.0),
        beacon("beacon_c5", xc - 0.1, 13.0, FRAC_PI_2),
        beacon("beacon_c6", xc - 2.3, 21.0, FRAC_PI_2),
    ];
    let layout = Layout {
        robot_radius_m: DEFAULT_ROBOT_RADIUS_M,
        start_a_m: [3.0, 15.0],
        goal_b_m: [xc - 1.2, yn + 3.5],
        start_heading_rad: 0.0,
        zones,
        doors,
        beacons,
        occupancy_zones: vec![
            "lobby".into(),
            "corridor_east".into(),
            "nurse_station".into(),
            "ward_b".into(),
        ],
        vitals_bed: BedSpec {
            id: "bed_b1".into(),
            pos_m: [xc - 1.2, yn + 6.2],
        },
        nurse_station_m: [47.0, 12.8],
        people_lanes: vec![
            Lane {
                id: "lobby_cross_w".into(),
                points_m: vec![[13.0, 8.6], [13.0, 21.4]],
                people: 3,
                speed_mps: 1.1,
            },
            Lane {
                id: "lobby_cross_e".into(),
                points_m: vec![[20.0, 8.6], [20.0, 14.8], [23.2, 14.8], [23.2, 21.4]],
                people: 2,
                speed_mps: 1.0,
            },
            Lane {
                id: "lobby_upper".into(),
                points_m: vec![[9.0, 20.5], [24.0, 20.5]],
                people: 2,
                speed_mps: 1.2,
            },
        ],
    };
    Ward {
        free,
        obstacle,
        grid,
        layout,
    }
}

/// Adds corridor lanes running 0.8 m beside the robot's actual route, so people pass it.
fn add_corridor_lanes(layout: &mut Layout, route: &Path, xc: f64) {
    let offset = 0.8;
    let margin = 0.45;
    let side = |v: f64, lo: f64, hi: f64| {
        if v - offset >= lo + margin {
            v - offset
        } else {
            (v + offset).min(hi - margin)
        }
    };
    let mut east = Vec::new();
    let mut north = Vec::new();
    let mut s = 0.0;
    while s <= route.length_m() {
        let p = route.point_at(s);
        if p[0] >= 27.0 && p[0] <= xc - 4.0 && p[1] <= CORRIDOR_Y1_M {
            east.push([p[0], side(p[1], CORRIDOR_Y0_M, CORRIDOR_Y1_M)]);
        } else if p[0] >= xc - 2.4 && p[1] >= 13.0 && p[1] <= WARD_WALL_Y_M - 1.5 {
            north.push([side(p[0], xc - 2.4, xc), p[1]]);
        }
        s += 3.0;
    }
    layout.people_lanes.push(Lane {
        id: "corridor_east".into(),
        points_m: east,
        people: 3,
        speed_mps: 1.2,
    });
    layout.people_lanes.push(Lane {
        id: "corridor_north".into(),
        points_m: north,
        people: 2,
        speed_mps: 1.1,
    });
}

/// Rounds coordinates to millimetres so the YAML reads cleanly.
fn tidy(layout: &mut Layout) {
    let mm = |v: &mut f64| *v = (*v * 1000.0).round() / 1000.0;
    let pt = |p: &mut [f64; 2]| p.iter_mut().for_each(mm);
    pt(&mut layout.start_a_m);
    pt(&mut layout.goal_b_m);
    pt(&mut layout.nurse_station_m);
    pt(&mut layout.vitals_bed.pos_m);
    for z in &mut layout.zones {
        pt(&mut z.rect.min_m);
        pt(&mut z.rect.max_m);
    }
    for d in &mut layout.doors {
        pt(&mut d.rect.min_m);
        pt(&mut d.rect.max_m);
    }
    for b in &mut layout.beacons {
        pt(&mut b.pos_m);
    }
    for l in &mut layout.people_lanes {
        l.points_m.iter_mut().for_each(pt);
    }
}

fn route_length(ward: &Ward) -> Result<(Path, f64), ward_nav::PlanError> {
    let inflated = ward.grid.inflate(ward.layout.robot_radius_m);
    let path = plan(&inflated, ward.layout.start_a_m, ward.layout.goal_b_m)?;
    let len = path.length_m();
    Ok((path, len))
}

/// Trinary PGM with unknown (205) beyond the walls, like a real SLAM map.
fn trinary_pgm(ward: &Ward) -> Vec<u8> {
    let (w, h) = (ward.grid.width, ward.grid.height);
    // Separable max-filter: a solid cell within WALL_CELLS of free space is wall.
    let mut near_row = vec![false; w * h];
    for r in 0..h {
        for c in 0..w {
            let lo = c.saturating_sub(WALL_CELLS);
            let hi = (c + WALL_CELLS).min(w - 1);
            near_row[r * w + c] = (lo..=hi).any(|k| ward.free[r * w + k]);
        }
    }
    let mut out =
        format!("P5\n# ward map generated by ward-nav gen_ward_map\n{w} {h}\n255\n").into_bytes();
    for img_row in 0..h {
        let r = h - 1 - img_row;
        for c in 0..w {
            let i = r * w + c;
            let v = if !ward.grid.occupied[i] {
                254
            } else {
                let lo = r.saturating_sub(WALL_CELLS);
                let hi = (r + WALL_CELLS).min(h - 1);
                if ward.obstacle[i] || (lo..=hi).any(|k| near_row[k * w + c]) {
                    0
                } else {
                    205
                }
            };
            out.push(v);
        }
    }
    out
}

fn ascii(ward: &Ward, route: &Path) {
    let step = 10; // 0.5 m per character
    let g = &ward.grid;
    let mut on_route = vec![false; g.width * g.height];
    let mut s = 0.0;
    while s <= route.length_m() {
        let p = route.point_at(s);
        if let Some((c, r)) = g.world_to_cell(p[0], p[1]) {
            on_route[(r / step) * g.width + c / step] = true;
        }
        s += 0.1;
    }
    for rr in (0..g.height / step).rev() {
        let line: String = (0..g.width / step)
            .map(|cc| {
                if on_route[rr * g.width + cc] {
                    return '*';
                }
                let occ = (0..step * step)
                    .filter(|k| g.occupied[(rr * step + k / step) * g.width + cc * step + k % step])
                    .count();
                if occ == 0 {
                    ' '
                } else if occ < step * step {
                    '+'
                } else {
                    '#'
                }
            })
            .collect();
        println!("{line}");
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let show_ascii = std::env::args().any(|a| a == "--ascii");
    // Route length grows one-for-one with the corridor's east end, so a secant search
    // converges in a few steps.
    let mut xc = 72.0;
    let mut best: Option<(f64, Ward, Path, f64)> = None;
    for _ in 0..6 {
        let ward = build(xc);
        let (path, len) = route_length(&ward)?;
        println!("corridor end x = {xc:.2} m -> route {len:.3} m");
        let err = len - TARGET_ROUTE_M;
        let done = err.abs() < 0.05;
        best = Some((xc, ward, path, len));
        if done {
            break;
        }
        xc -= err;
        // Snap to whole cells so the walls land on the grid exactly.
        xc = (xc / RES_M).round() * RES_M;
    }
    let (xc, mut ward, path, len) = best.ok_or("no map built")?;
    if !(93.0..=97.0).contains(&len) || xc + 0.7 > 80.0 {
        return Err(
            format!("could not tune the route: {len:.2} m with corridor end {xc:.2} m").into(),
        );
    }
    add_corridor_lanes(&mut ward.layout, &path, xc);
    tidy(&mut ward.layout);
    ward.layout.validate()?;
    if show_ascii {
        ascii(&ward, &path);
    }

    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../sim/maps");
    std::fs::create_dir_all(&dir)?;
    std::fs::write(dir.join("ward.pgm"), trinary_pgm(&ward))?;
    std::fs::write(dir.join("ward.yaml"), ward.grid.yaml_text("ward.pgm"))?;
    let header = "# Semantic layer of the ward map (ward.yaml / ward.pgm), SI units.\n# Generated by `cargo run -p ward-nav --example gen_ward_map`; edit the generator, not this file.\n";
    std::fs::write(
        dir.join("ward_layout.yaml"),
        format!("{header}{}", ward.layout.to_yaml_string()?),
    )?;

    let reloaded = OccupancyGrid::load_yaml(&dir.join("ward.yaml"))?;
    if reloaded.occupied != ward.grid.occupied {
        return Err("written map does not reload to the same grid".into());
    }
    println!(
        "wrote {} ({}x{} cells, {:.1} m x {:.1} m), route {:.2} m with {} points",
        dir.display(),
        ward.grid.width,
        ward.grid.height,
        ward.grid.width_m(),
        ward.grid.height_m(),
        len,
        path.points_m.len()
    );
    Ok(())
}
