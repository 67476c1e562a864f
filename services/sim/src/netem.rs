//! [`NetemTask`]: the emulated network between the operators and the robots.
//! Anything published under `netem/up/<key>` is delivered to `<key>` after
//! its robot's uplink delay; each robot's telemetry and acks are copied to
//! `netem/down/<key>` after its downlink delay. A network forwards bytes: it
//! neither decodes nor judges them.
//!
//! Its clock is its timer: a message enters its robot's delay line at the
//! time of the last tick, and whatever is due goes out at each tick and at
//! once when it arrives (a zero-delay link does not wait for a tick). In
//! lockstep the ticks are the simulation's, opened once every teleop gateway
//! has sent the tick's commands.

use ward_proto::{Id, KeyKind, Keys};
use ward_runtime::{Outbox, Task, TaskId};
use ward_sim::{DelayLine, DelayProfile};

/// Service name used for liveliness and watermarks.
pub const SERVICE: &str = "netem";

/// One robot's link: what it delays each way.
#[derive(Debug, Clone)]
pub struct NetemLink {
    pub robot: Id,
    pub uplink: DelayProfile,
    pub downlink: DelayProfile,
}

#[derive(Debug, Clone)]
pub struct NetemConfig {
    pub site: Id,
    pub instance: Id,
    /// The robots' links, in the fleet's order (at least one).
    pub links: Vec<NetemLink>,
    /// The delay lines' jitter and loss streams derive from it.
    pub seed: u64,
}

struct Link {
    robot: Id,
    up: DelayLine<(String, Vec<u8>)>,
    down: DelayLine<(String, Vec<u8>)>,
}

pub struct NetemTask {
    id: TaskId,
    keys: Keys,
    links: Vec<Link>,
    /// The last tick's time, s.
    t_s: f64,
    released: Vec<(String, Vec<u8>)>,
}

impl NetemTask {
    pub fn new(cfg: NetemConfig) -> anyhow::Result<Self> {
        anyhow::ensure!(
            !cfg.links.is_empty(),
            "the network needs at least one robot"
        );
        let links = cfg
            .links
            .iter()
            .enumerate()
            .map(|(i, l)| {
                // The first robot's streams are a one-robot ward's.
                let name = |dir: &str| match i {
                    0 => format!("netem/{dir}"),
                    i => format!("netem/{dir}/{i}"),
                };
                anyhow::Ok(Link {
                    robot: l.robot.clone(),
                    up: DelayLine::with_rng(
                        l.uplink.clone(),
                        ward_sim::rng::stream(cfg.seed, &name("up")),
                    )?,
                    down: DelayLine::with_rng(
                        l.downlink.clone(),
                        ward_sim::rng::stream(cfg.seed, &name("down")),
                    )?,
                })
            })
            .collect::<anyhow::Result<Vec<_>>>()?;
        Ok(NetemTask {
            id: TaskId {
                service: Id::new(SERVICE)?,
                instance: cfg.instance.clone(),
            },
            keys: Keys::new(cfg.site.clone()),
            links,
            t_s: 0.0,
            released: Vec::new(),
        })
    }

    fn link_of(&self, robot: Option<&Id>) -> Option<usize> {
        robot.and_then(|id| self.links.iter().position(|l| &l.robot == id))
    }

    /// Delivers whatever is due by now.
    fn release(&mut self, out: &mut Outbox) {
        self.released.clear();
        for l in &mut self.links {
            l.up.pop_due(self.t_s, &mut self.released);
            l.down.pop_due(self.t_s, &mut self.released);
        }
        for (k, p) in self.released.drain(..) {
            out.forward(k, p);
        }
    }
}

impl Task for NetemTask {
    fn id(&self) -> &TaskId {
        &self.id
    }

    fn subscriptions(&self) -> Vec<String> {
        let mut s = vec![self.keys.all_netem_up()];
        for l in &self.links {
            s.push(self.keys.robot_telemetry(&l.robot));
            s.push(self.keys.robot_ack(&l.robot));
        }
        s
    }

    fn on_message(&mut self, key: &str, payload: &[u8], out: &mut Outbox) {
        let t = self.t_s;
        match Keys::parse(key).map(|p| p.kind) {
            Ok(KeyKind::NetemUp { rest }) => {
                let inner = self.keys.unwrap_netem(&rest);
                let robot = Keys::parse(&inner)
                    .ok()
                    .and_then(|p| p.kind.robot().cloned());
                let i = self.link_of(robot.as_ref()).unwrap_or(0);
                let _ = self.links[i].up.push(t, (inner, payload.to_vec()));
            }
            Ok(kind @ (KeyKind::RobotTelemetry { .. } | KeyKind::RobotAck { .. })) => {
                if let (Some(i), Ok(down)) = (self.link_of(kind.robot()), self.keys.netem_down(key))
                {
                    let _ = self.links[i].down.push(t, (down, payload.to_vec()));
                }
            }
            _ => {}
        }
        self.release(out);
    }

    fn timer_period_s(&self) -> Option<f64> {
        Some(ward_sim::TICK_S)
    }

    fn on_timer(&mut self, now_s: f64, out: &mut Outbox) {
        self.t_s = self.t_s.max(now_s);
        self.release(out);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn id(s: &str) -> Id {
        Id::new(s).expect("id")
    }

    fn netem(up_s: f64, down_s: f64) -> NetemTask {
        NetemTask::new(NetemConfig {
            site: id("gh1"),
            instance: id("main"),
            links: vec![
                NetemLink {
                    robot: id("r1"),
                    uplink: DelayProfile::constant(up_s),
                    downlink: DelayProfile::constant(down_s),
                },
                NetemLink {
                    robot: id("r2"),
                    uplink: DelayProfile::constant(0.0),
                    downlink: DelayProfile::constant(0.0),
                },
            ],
            seed: 1,
        })
        .expect("netem")
    }

    fn keys_out(out: &mut Outbox) -> Vec<(String, Vec<u8>)> {
        out.drain().map(|o| (o.key, o.payload)).collect()
    }

    #[test]
    fn each_robot_s_link_delays_its_own_traffic_and_forwards_the_bytes_as_they_are() {
        let mut n = netem(1.0, 0.5);
        let mut out = Outbox::new(n.id());
        let bytes = vec![0xde, 0xad];
        n.on_message("ward/gh1/netem/up/robot/r1/cmd", &bytes, &mut out);
        n.on_message("ward/gh1/netem/up/robot/r2/cmd", &bytes, &mut out);
        n.on_message("ward/gh1/robot/r1/telemetry", &bytes, &mut out);
        assert_eq!(
            keys_out(&mut out),
            [("ward/gh1/robot/r2/cmd".to_string(), bytes.clone())],
            "r2's link has no delay: out at once, unchanged"
        );
        n.on_timer(0.4, &mut out);
        assert!(keys_out(&mut out).is_empty());
        n.on_timer(0.5, &mut out);
        assert_eq!(
            keys_out(&mut out),
            [(
                "ward/gh1/netem/down/robot/r1/telemetry".to_string(),
                bytes.clone()
            )]
        );
        n.on_timer(1.0, &mut out);
        assert_eq!(
            keys_out(&mut out),
            [("ward/gh1/robot/r1/cmd".to_string(), bytes)]
        );
        // Keys of no robot of its own are not carried.
        n.on_message("ward/gh1/robot/r9/telemetry", &[1], &mut out);
        n.on_timer(5.0, &mut out);
        assert!(keys_out(&mut out).is_empty());
    }
}
