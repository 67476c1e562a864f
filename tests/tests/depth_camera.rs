//! The depth camera end to end: the simulated body's frames, encoded as on
//! the wire, drive a real robot agent round the busy ward, and what the
//! agent's perception makes of them is checked against the world's truth
//! every tick: the people it should see are found where they are, and what
//! it reports as a body is a person.

use ward_proto::{decode, encode, Actuation, ControllerKind, Id, Keys};
use ward_robot_agent::{AgentConfig, RobotAgent};
use ward_runtime::{Outbox, Task};
use ward_sim::dynamics::DriveInput;
use ward_sim::scenario::Scenario;
use ward_sim::{World, WorldConfig};

/// Ten minutes of the ward at 10 Hz: a leg and a half.
const TICKS: u64 = 6000;

fn id(s: &str) -> Id {
    Id::new(s).expect("id")
}

#[test]
fn the_agent_sees_the_wards_people_through_its_camera() {
    let sc = Scenario::busy();
    let mission = sc.mission();
    let mut wc = WorldConfig::new(3, id("r1"));
    wc.crowd = sc.people.crowd();
    wc.doors = sc.doors.params();
    wc.camera = sc.camera.clone();
    let mut world = World::new(wc, mission.clone()).expect("world");
    let keys = Keys::new(id("gh1"));
    let mut agent = RobotAgent::new(
        AgentConfig::new(id("gh1"), id("r1"), ControllerKind::Spid),
        mission.clone(),
    )
    .expect("agent");
    let mut out = Outbox::new(agent.id());
    let (hw_key, depth_key, act_key) = (
        keys.hw_state(&id("r1")),
        keys.hw_depth(&id("r1")),
        keys.hw_actuation(&id("r1")),
    );
    let cam = &sc.camera;
    let half_fov = (cam.fov_deg / 2.0).to_radians();
    let r_robot = mission.layout.robot_radius_m;
    let r_person = sc.people.person_radius_m;
    let (mut visible, mut found, mut reported, mut real) = (0u32, 0u32, 0u32, 0u32);
    let mut input = DriveInput::default();
    for k in 0..TICKS {
        if let Some(scan) = world.depth_scan(0) {
            agent.on_message(&depth_key, &encode("sim/main", k, 0.0, &scan), &mut out);
        }
        let hw = world.hw_state(0);
        agent.on_message(&hw_key, &encode("sim/main", k, 0.0, &hw), &mut out);
        for o in out.drain() {
            if o.key == act_key {
                let a = decode::<Actuation>(&o.key, &o.payload)
                    .expect("actuation")
                    .body;
                input = DriveInput {
                    duty_l: a.duty[0],
                    duty_r: a.duty[1],
                    brake: a.brake,
                };
            }
        }
        let truth = world.truth();
        let pose = world.pose(0);
        let (c, s) = (pose.theta_rad.cos(), pose.theta_rad.sin());
        let cam_at = [pose.x_m + r_robot * c, pose.y_m + r_robot * s];
        let t = world.t_s();
        let bodies: Vec<[f64; 2]> = agent
            .perception()
            .bodies()
            .iter()
            .filter(|b| (b.seen_s - t).abs() < 1e-6)
            .map(|b| b.pos_m)
            .collect();
        // Each person in plain view: in the fan, within 5 m, no wall between, and
        // not behind someone else.
        for p in &truth.people {
            let d = [p.x_m - cam_at[0], p.y_m - cam_at[1]];
            let range = d[0].hypot(d[1]);
            let bearing = ward_robot_agent::pursuit::wrap_pi(d[1].atan2(d[0]) - pose.theta_rad);
            let wall = mission
                .grid
                .raycast(cam_at[0], cam_at[1], d[1].atan2(d[0]), range);
            let shadowed = truth.people.iter().any(|q| {
                let e = [q.x_m - cam_at[0], q.y_m - cam_at[1]];
                let along = (e[0] * d[0] + e[1] * d[1]) / range;
                let off = (e[0] * d[1] - e[1] * d[0]).abs() / range;
                q.id != p.id && along > 0.0 && along < range && off < 3.0 * r_person
            });
            let edge = half_fov - (r_person / range).asin();
            if range > 5.0 || bearing.abs() > edge || wall < range - r_person || shadowed {
                continue;
            }
            visible += 1;
            if bodies
                .iter()
                .any(|b| (b[0] - p.x_m).hypot(b[1] - p.y_m) < 0.35)
            {
                found += 1;
            }
        }
        for b in &bodies {
            reported += 1;
            if truth
                .people
                .iter()
                .any(|p| (b[0] - p.x_m).hypot(b[1] - p.y_m) < 0.5)
            {
                real += 1;
            }
        }
        world.step(&[input]);
    }
    let recall = f64::from(found) / f64::from(visible.max(1));
    let precision = f64::from(real) / f64::from(reported.max(1));
    println!(
        "people in plain view {visible} person-frames, found {found} ({recall:.3}); \
         bodies reported {reported}, a person {real} ({precision:.3}); {} frames",
        agent.perception().frames()
    );
    assert!(visible > 500, "the drive must pass people: {visible}");
    assert!(recall >= 0.9, "recall {recall:.3}");
    assert!(precision >= 0.95, "precision {precision:.3}");
    assert_eq!(
        agent.rejections.total(),
        0,
        "the sim's frames are all valid"
    );
    assert_eq!(agent.perception().frames(), TICKS);
}
