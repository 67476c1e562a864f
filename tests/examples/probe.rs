//! Debug probe: prints the robot's telemetry (safety rule, speeds) over a time window.
use ward_proto::{decode, Telemetry};
use ward_runtime::{InProc, Outbox, Task, TaskId};

struct Probe {
    id: TaskId,
    key: String,
    from: f64,
    to: f64,
}
impl Task for Probe {
    fn id(&self) -> &TaskId {
        &self.id
    }
    fn subscriptions(&self) -> Vec<String> {
        vec![self.key.clone()]
    }
    fn on_message(&mut self, key: &str, payload: &[u8], _out: &mut Outbox) {
        if let Ok(e) = decode::<Telemetry>(key, payload) {
            let t = e.body;
            if t.t_s >= self.from && t.t_s <= self.to && (t.tick % 5 == 0) {
                println!(
                    "t={:.1} ({:.2},{:.2},{:.2}) v={:.2} target={:.2} plan={:.2} safety={:?} s={:.1}",
                    t.t_s, t.pose.x_m, t.pose.y_m, t.pose.theta_rad, t.v_mps, t.v_target_mps, t.v_plan_mps, t.safety, t.route_s_m
                );
            }
        }
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let ctrl = args
        .get(1)
        .map(|s| s.parse().expect("controller"))
        .unwrap_or(ward_proto::ControllerKind::Oracle);
    let seed: u64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(1);
    let from: f64 = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(0.0);
    let to: f64 = args.get(4).and_then(|s| s.parse().ok()).unwrap_or(60.0);
    let sc = ward_tests::scenario(seed, ctrl, 30.0, to + 1.0);
    let tasks = sc.build(ward_nav::Mission::embedded_ward()).expect("tasks");
    let keys = ward_proto::Keys::new(sc.site.clone());
    let mut bus = InProc::new();
    bus.add(Box::new(tasks.sim));
    bus.add(Box::new(tasks.sensors));
    bus.add(Box::new(tasks.teleop));
    bus.add(Box::new(tasks.agent));
    bus.add(Box::new(Probe {
        id: TaskId::new("probe", "p").expect("id"),
        key: keys.robot_telemetry(&sc.robot),
        from,
        to,
    }));
    bus.start();
    bus.run();
}
