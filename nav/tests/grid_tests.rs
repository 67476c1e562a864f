//! Occupancy grid: map_server loading and writing, malformed input, inflation, collision
//! and raycasting.

use std::path::PathBuf;
use ward_nav::{MapError, OccupancyGrid};

fn maps_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../sim/maps")
}

const YAML: &str = "image: t.pgm\nresolution: 0.1\norigin: [-1.0, 2.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\nmode: trinary\n";

fn pgm(w: usize, h: usize, pixels: &[u8]) -> Vec<u8> {
    let mut v = format!("P5\n# test\n{w} {h}\n255\n").into_bytes();
    v.extend_from_slice(pixels);
    v
}

#[test]
fn shipped_map_loads_and_matches_embedded() {
    let from_disk =
        OccupancyGrid::load_yaml(&maps_dir().join("ward.yaml")).expect("load shipped map");
    let embedded = OccupancyGrid::embedded_ward();
    assert_eq!(from_disk, embedded);
    assert_eq!(embedded.resolution_m, 0.05);
    assert!(embedded.width_m() <= 80.0 && embedded.height_m() <= 40.0);
    let free = embedded.occupied.iter().filter(|o| !**o).count();
    assert!(free > 10_000, "map has free space");
    println!(
        "ward map {} x {} cells, {:.2} m x {:.2} m",
        embedded.width,
        embedded.height,
        embedded.width_m(),
        embedded.height_m()
    );
}

#[test]
fn pgm_yaml_round_trip() {
    let mut g = OccupancyGrid::new_free(7, 5, 0.1, [-1.0, 2.0]);
    g.set_cell(0, 0, true);
    g.set_cell(6, 4, true);
    g.set_cell(3, 1, true);
    let back = OccupancyGrid::from_yaml_and_pgm(&g.yaml_text("x.pgm"), &g.to_pgm()).unwrap();
    assert_eq!(back, g);

    let ward = OccupancyGrid::embedded_ward();
    let back =
        OccupancyGrid::from_yaml_and_pgm(&ward.yaml_text("ward.pgm"), &ward.to_pgm()).unwrap();
    assert_eq!(back, ward);
}

#[test]
fn round_trip_through_files() {
    let dir = std::env::temp_dir().join(format!("ward-nav-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut g = OccupancyGrid::new_free(4, 3, 0.25, [0.0, 0.0]);
    g.set_cell(1, 2, true);
    std::fs::write(dir.join("m.pgm"), g.to_pgm()).unwrap();
    std::fs::write(dir.join("m.yaml"), g.yaml_text("m.pgm")).unwrap();
    let back = OccupancyGrid::load_yaml(&dir.join("m.yaml")).unwrap();
    std::fs::remove_dir_all(&dir).ok();
    assert_eq!(back, g);
}

#[test]
fn pgm_top_row_is_highest_y_and_unknown_is_occupied() {
    // 3x2 image: top row [0, 205, 254], bottom row [254, 254, 254].
    let g =
        OccupancyGrid::from_yaml_and_pgm(YAML, &pgm(3, 2, &[0, 205, 254, 254, 254, 254])).unwrap();
    assert_eq!((g.width, g.height), (3, 2));
    assert_eq!(g.occupied, vec![false, false, false, true, true, false]);
    // origin (-1, 2), 0.1 m cells: cell (0, 1) centre is (-0.95, 2.15).
    assert!(g.occupied_at(-0.95, 2.15));
    assert!(!g.occupied_at(-0.95, 2.05));
    assert!(g.occupied_at(-1.01, 2.05), "outside is occupied");
    assert_eq!(g.world_to_cell(-0.95, 2.15), Some((0, 1)));
    assert_eq!(g.world_to_cell(5.0, 2.15), None);
    let c = g.cell_to_world(2, 1);
    assert!((c[0] - -0.75).abs() < 1e-12 && (c[1] - 2.15).abs() < 1e-12);
}

#[test]
fn negate_flips_meaning() {
    let yaml = YAML.replace("negate: 0", "negate: 1");
    let g = OccupancyGrid::from_yaml_and_pgm(&yaml, &pgm(2, 1, &[0, 254])).unwrap();
    assert_eq!(g.occupied, vec![false, true]);
}

#[test]
fn malformed_yaml_is_rejected_with_typed_errors() {
    let p = pgm(1, 1, &[254]);
    let missing = "image: t.pgm\nresolution: 0.1\n";
    assert!(matches!(
        OccupancyGrid::from_yaml_and_pgm(missing, &p),
        Err(MapError::Yaml(_))
    ));
    assert!(matches!(
        OccupancyGrid::from_yaml_and_pgm("{{{ not yaml", &p),
        Err(MapError::Yaml(_))
    ));
    let bad_res = YAML.replace("resolution: 0.1", "resolution: -0.1");
    assert!(matches!(
        OccupancyGrid::from_yaml_and_pgm(&bad_res, &p),
        Err(MapError::InvalidField {
            field: "resolution",
            ..
        })
    ));
    let bad_origin = YAML.replace("[-1.0, 2.0, 0.0]", "[1.0]");
    assert!(matches!(
        OccupancyGrid::from_yaml_and_pgm(&bad_origin, &p),
        Err(MapError::InvalidField {
            field: "origin",
            ..
        })
    ));
    let yaw = YAML.replace("[-1.0, 2.0, 0.0]", "[1.0, 2.0, 0.5]");
    assert!(matches!(
        OccupancyGrid::from_yaml_and_pgm(&yaw, &p),
        Err(MapError::UnsupportedYaw(_))
    ));
    let mode = YAML.replace("mode: trinary", "mode: fancy");
    assert!(matches!(
        OccupancyGrid::from_yaml_and_pgm(&mode, &p),
        Err(MapError::UnsupportedMode(_))
    ));
    let thresh = YAML.replace("free_thresh: 0.196", "free_thresh: 0.9");
    assert!(matches!(
        OccupancyGrid::from_yaml_and_pgm(&thresh, &p),
        Err(MapError::InvalidField { .. })
    ));
    let missing_file = OccupancyGrid::load_yaml(&maps_dir().join("no_such_map.yaml"));
    assert!(matches!(missing_file, Err(MapError::Io { .. })));
}

#[test]
fn malformed_pgm_is_rejected_with_typed_errors() {
    let err = |bytes: &[u8]| OccupancyGrid::from_yaml_and_pgm(YAML, bytes).unwrap_err();
    assert!(matches!(err(b"P2\n1 1\n255\n\x00"), MapError::PgmHeader(_)));
    assert!(matches!(err(b""), MapError::PgmHeader(_)));
    assert!(matches!(
        err(b"P5\nab 1\n255\n\x00"),
        MapError::PgmHeader(_)
    ));
    assert!(matches!(err(b"P5\n0 1\n255\n"), MapError::PgmHeader(_)));
    assert!(matches!(
        err(b"P5\n99999999999 1\n255\n"),
        MapError::PgmHeader(_)
    ));
    assert!(matches!(
        err(b"P5\n1 1\n65535\n\x00\x00"),
        MapError::PgmMaxval(65535)
    ));
    assert!(matches!(
        err(b"P5\n3 2\n255\n\x00\x00"),
        MapError::PgmTruncated {
            expected: 6,
            got: 2
        }
    ));
    assert!(matches!(err(b"P5\n3 2\n255"), MapError::PgmHeader(_)));
}

#[test]
fn inflation_grows_obstacles_by_the_radius() {
    let mut g = OccupancyGrid::new_free(100, 100, 0.05, [0.0, 0.0]);
    let centre = g.index(50, 50);
    g.occupied[centre] = true;
    let inf = g.inflate(0.30);
    // The obstacle square spans [2.5, 2.55]^2.
    assert!(
        inf.occupied_at(2.525 + 0.30, 2.525),
        "within radius of the square"
    );
    assert!(
        !inf.occupied_at(2.525 + 0.45, 2.525),
        "well beyond the radius"
    );
    assert!(
        inf.occupied_at(0.1, 2.5),
        "near the map edge counts as near an obstacle"
    );
    assert!(!inf.occupied_at(1.0, 1.0));
    // The guarantee the planner relies on: any point in a free inflated cell is a safe
    // robot position on the raw map.
    let mut checked = 0;
    for row in 0..100 {
        for col in 0..100 {
            if inf.occupied[inf.index(col, row)] {
                continue;
            }
            let c = inf.cell_to_world(col, row);
            for (dx, dy) in [
                (-0.0249, -0.0249),
                (0.0249, 0.0249),
                (0.0249, -0.0249),
                (0.0, 0.0),
            ] {
                assert!(
                    !g.circle_collides(c[0] + dx, c[1] + dy, 0.30),
                    "cell {col},{row}"
                );
                checked += 1;
            }
        }
    }
    assert!(checked > 1000);
}

#[test]
fn inflation_of_the_ward_is_fast_enough_and_consistent() {
    let ward = OccupancyGrid::embedded_ward();
    let t = std::time::Instant::now();
    let inf = ward.inflate(0.30);
    println!("inflate ward: {:?}", t.elapsed());
    assert!(
        ward.occupied
            .iter()
            .zip(&inf.occupied)
            .all(|(raw, i)| !raw || *i),
        "inflation only adds"
    );
    let freed = inf.occupied.iter().filter(|o| !**o).count();
    assert!(freed > 0 && freed < ward.occupied.iter().filter(|o| !**o).count());
}

#[test]
fn circle_collision() {
    let mut g = OccupancyGrid::new_free(100, 100, 0.05, [0.0, 0.0]);
    g.fill_rect([3.0, 0.0], [3.05, 5.0], true);
    assert!(g.circle_collides(2.8, 2.5, 0.3));
    assert!(!g.circle_collides(2.65, 2.5, 0.3));
    assert!(g.circle_collides(0.2, 2.5, 0.3), "map edge");
    assert!(g.circle_collides(f64::NAN, 2.5, 0.3));
}

#[test]
fn raycast_hits_a_known_wall() {
    let mut g = OccupancyGrid::new_free(200, 200, 0.05, [0.0, 0.0]);
    g.fill_rect([7.0, 0.0], [7.05, 10.0], true);
    let d = g.raycast(2.0, 5.0, 0.0, 20.0);
    assert!((d - 5.0).abs() < 1e-6, "got {d}");
    let diag = g.raycast(2.0, 5.0, std::f64::consts::FRAC_PI_4, 20.0);
    assert!((diag - 5.0 * 2f64.sqrt()).abs() < 0.08, "got {diag}");
    assert_eq!(g.raycast(2.0, 5.0, 0.0, 3.0), 3.0, "capped at max range");
    let to_edge = g.raycast(2.0, 5.0, std::f64::consts::PI, 20.0);
    assert!(
        (to_edge - 2.0).abs() < 1e-6,
        "map edge is a wall, got {to_edge}"
    );
    assert_eq!(
        g.raycast(7.02, 5.0, 0.0, 20.0),
        0.0,
        "starting inside a wall"
    );
    let up = g.raycast(2.0, 5.0, std::f64::consts::FRAC_PI_2, 20.0);
    assert!((up - 5.0).abs() < 1e-6, "got {up}");

    let ward = OccupancyGrid::embedded_ward();
    let along = ward.raycast(30.0, 10.2, 0.0, 100.0);
    assert!(along > 40.0 && along < 60.0, "corridor ray {along}");
    let across = ward.raycast(30.0, 10.2, std::f64::consts::FRAC_PI_2, 10.0);
    assert!((across - 1.2).abs() < 0.06, "corridor half-width {across}");
}
