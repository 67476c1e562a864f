//! Pins the busy ward's trajectories bit for bit: every tick of ground truth
//! (pose, speed, operator intent, plan, contacts, clearance) of a few trials
//! is hashed. A change to the world file, the planner, the simulator or a
//! controller that moves them must update these hashes on purpose, and its
//! commit says why; a refactor must leave them alone.

use std::hash::Hasher;

use ward::trial::Trial;
use ward_proto::ControllerKind;
use ward_sim::scenario::Scenario as WorldScenario;
use ward_sim::DelayProfile;

/// FNV-1a over the bits of every field of every tick.
fn trace_hash(trace: &[ward_sim_service::TickRecord]) -> u64 {
    struct Fnv(u64);
    impl Hasher for Fnv {
        fn finish(&self) -> u64 {
            self.0
        }
        fn write(&mut self, bytes: &[u8]) {
            for b in bytes {
                self.0 ^= u64::from(*b);
                self.0 = self.0.wrapping_mul(0x100_0000_01b3);
            }
        }
    }
    let mut h = Fnv(0xcbf2_9ce4_8422_2325);
    for r in trace {
        h.write_u64(r.tick);
        for v in [
            r.t_s,
            r.x_m,
            r.y_m,
            r.theta_rad,
            r.v_mps,
            r.v_ref_mps,
            r.v_plan_mps,
            r.clearance_m,
        ] {
            h.write_u64(v.to_bits());
        }
        h.write_u32(r.collisions);
        h.write_u32(r.goals_reached);
    }
    h.finish()
}

fn run(seed: u64, controller: ControllerKind) -> (usize, u64) {
    let mut sc = Trial::new(seed, controller, DelayProfile::constant(30.0));
    sc.world = WorldScenario::load("busy").expect("the busy scenario file loads");
    sc.duration_s = Some(900.0);
    let trace = sc.run_inproc(sc.world.mission()).expect("trial runs");
    (trace.len(), trace_hash(&trace))
}

#[test]
fn busy_ward_trajectories_are_pinned() {
    let got: Vec<(u64, &str, usize, u64)> = [
        (1, ControllerKind::Spid),
        (2, ControllerKind::Spid),
        (3, ControllerKind::Naive),
        (4, ControllerKind::Oracle),
    ]
    .into_iter()
    .map(|(seed, c)| {
        let (n, h) = run(seed, c);
        (seed, c.as_str(), n, h)
    })
    .collect();
    for g in &got {
        eprintln!("{g:?}");
    }
    let want: [(u64, &str, usize, u64); 4] = [
        (1, "spid", 9000, 3355486908572120011),
        (2, "spid", 9000, 13606120092432749018),
        (3, "naive", 9000, 3889482797164445306),
        (4, "oracle", 9000, 1436350682839476851),
    ];
    assert_eq!(got, want);
}

/// Watching a run (who drove, from the robot's telemetry; the predictive
/// display's log) leaves its trajectory alone, tick for tick.
#[test]
fn an_observed_run_drives_as_an_unobserved_one() {
    let mut sc = Trial::new(4, ControllerKind::Predictor, DelayProfile::constant(0.5));
    sc.world = WorldScenario::load("busy").expect("the busy scenario file loads");
    sc.duration_s = Some(300.0);
    let plain = sc.run_inproc(sc.world.mission()).expect("trial runs");
    let observed = sc
        .run_inproc_observed(sc.world.mission(), true)
        .expect("observed trial runs");
    assert_eq!(plain.len(), observed.trace.len());
    assert!(
        plain == observed.trace,
        "the observed run drove otherwise: hashes {:x} and {:x}",
        trace_hash(&plain),
        trace_hash(&observed.trace)
    );
    let d = observed.drivers.expect("predictor reports who drives");
    assert!(d.frames >= 2900, "{d:?}");
}
