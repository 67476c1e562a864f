//! Door schedule, automatic opener and geometry.

use ward_nav::{DoorSpec, Rect};
use ward_sim::doors::*;
use ward_sim::rng::stream;

const DT_S: f64 = 0.1;

fn spec(id: &str) -> DoorSpec {
    // A leaf across a 2.4 m passage at x = 10.
    DoorSpec {
        id: id.into(),
        rect: Rect::new([10.0, 0.0], [10.2, 2.4]),
        auto_open_range_m: 2.0,
    }
}

fn closed_door(rng: &mut rand_chacha::ChaCha8Rng) -> Doors {
    let mut d = Doors::new(&[spec("d")], rng);
    assert!(d.set_target("d", false, rng));
    // Let the leaf swing shut, with the robot far away.
    for _ in 0..30 {
        d.step(DT_S, &[[100.0, 100.0]], rng);
    }
    d
}

#[test]
fn schedule_is_deterministic_and_alternates_within_bounds() {
    let trace = |seed| {
        let mut rng = stream(seed, "doors");
        let mut d = Doors::new(&[spec("a"), spec("b")], &mut rng);
        let mut out = Vec::new();
        for _ in 0..20_000 {
            d.step(DT_S, &[[100.0, 100.0]], &mut rng);
            out.push(d.iter().map(|(_, f)| f).collect::<Vec<_>>());
        }
        out
    };
    let a = trace(3);
    assert_eq!(a, trace(3));
    assert_ne!(a, trace(4));
    // Door "a": measure fully-closed runs; each is shorter than the longest closed period.
    let fracs: Vec<f64> = a.iter().map(|v| v[0]).collect();
    assert!(fracs.iter().all(|f| (0.0..=1.0).contains(f)));
    let mut run = 0usize;
    let mut longest_closed = 0usize;
    let mut transitions = 0;
    for w in fracs.windows(2) {
        if w[1] < 0.9 {
            run += 1;
        } else {
            longest_closed = longest_closed.max(run);
            run = 0;
        }
        if (w[0] >= 0.9) != (w[1] >= 0.9) {
            transitions += 1;
        }
        // Leaf speed: at most 0.5 per second.
        assert!((w[1] - w[0]).abs() <= 0.5 * DT_S + 1e-12);
    }
    // 2000 s with ~100 s cycles: a dozen or more open/close cycles.
    assert!(transitions >= 20, "transitions {transitions}");
    // Closed ≤ 30 s plus ~2×1.8 s of leaf travel below 0.9.
    assert!(
        (longest_closed as f64) * DT_S <= 34.0,
        "closed for {}",
        longest_closed as f64 * DT_S
    );
}

#[test]
fn closed_door_blocks_and_raycasts() {
    let mut rng = stream(1, "doors");
    let d = closed_door(&mut rng);
    assert_eq!(d.iter().next(), Some(("d", 0.0)));
    assert!(d.blocks([9.8, 1.2], 0.3));
    assert!(!d.blocks([9.0, 1.2], 0.3));
    let r = d.raycast(5.0, 1.2, 0.0, 20.0);
    assert!((r - 5.0).abs() < 1e-9, "range {r}");
    assert_eq!(d.raycast(5.0, 1.2, std::f64::consts::PI, 20.0), 20.0);
    assert_eq!(d.raycast(5.0, 1.2, 0.0, 3.0), 3.0);
    assert_eq!(d.raycast(10.1, 1.0, 0.0, 3.0), 0.0);
    // Diagonal ray through the leaf.
    let diag = d.raycast(9.0, 0.2, 0.5, 20.0);
    assert!((diag - 1.0 / 0.5f64.cos()).abs() < 1e-9, "diag {diag}");
}

#[test]
fn robot_waiting_two_seconds_opens_the_door() {
    let mut rng = stream(2, "doors");
    let mut d = closed_door(&mut rng);
    let robot = [8.5, 1.2]; // 1.5 m from the leaf, inside the 2 m range
    let mut t = 0.0;
    while d.iter().next().map(|x| x.1) == Some(0.0) && t < 10.0 {
        d.step(DT_S, &[robot], &mut rng);
        t += DT_S;
    }
    // Opener fires at 2 s; the leaf then starts moving on the same step.
    assert!((1.9..=2.25).contains(&t), "started opening after {t} s");
    for _ in 0..25 {
        d.step(DT_S, &[robot], &mut rng);
    }
    assert!(!d.blocks([9.8, 1.2], 0.3), "door should be open now");
    assert_eq!(d.raycast(5.0, 1.2, 0.0, 20.0), 20.0);
    // While the robot stays near, the door never closes on it.
    for _ in 0..3000 {
        d.step(DT_S, &[robot], &mut rng);
        assert!(!d.blocks([9.8, 1.2], 0.3));
    }
}

#[test]
fn robot_passing_briefly_does_not_trigger_opener() {
    let mut rng = stream(5, "doors");
    let mut d = closed_door(&mut rng);
    for i in 0..100 {
        // 1.5 s near, then away, repeatedly: the dwell timer resets.
        let robot = if i % 20 < 15 { [8.5, 1.2] } else { [0.0, 1.2] };
        d.step(DT_S, &[robot], &mut rng);
    }
    let g = d.get("d").expect("door");
    // Either still closed or opened by its own schedule; never by the robot.
    assert!(g.open_frac == 0.0 || g.target_open);
}
