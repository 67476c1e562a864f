//! The teleop gateway: the operator's side of the platform. It takes the
//! operator's input (here the scripted operator on `sim/operator/<robot>`;
//! the dashboard's HTTP API plugs into [`TeleopGateway::submit`] next),
//! validates it, and publishes it as an [`OperatorCommand`] on the robot's
//! command key — through the emulated uplink (`netem/up/...`) in simulation,
//! directly in a deployment. It keeps the latest (downlink-delayed) telemetry
//! and acks the robot sends back.

use ward_proto::{decode, Action, Id, Keys, OperatorCommand, RejectReason, Telemetry, Watermark};
use ward_runtime::{Counter, Outbox, Rejections, Task, TaskId};

pub const SERVICE: &str = "teleop-gateway";

#[derive(Debug, Clone)]
pub struct TeleopConfig {
    pub site: Id,
    pub instance: Id,
    pub robot: Id,
    /// Send commands through the simulated network (`netem/up/...`).
    pub via_netem: bool,
    /// Take operator input from the scripted operator.
    pub scripted: bool,
    pub lockstep: bool,
    /// Control tick of the lockstep clock, s (maps intent stamps to ticks).
    pub tick_s: f64,
}

pub struct TeleopGateway {
    id: TaskId,
    keys: Keys,
    cfg: TeleopConfig,
    cmd_key: String,
    intent_key: String,
    telemetry_key: String,
    pub last_telemetry: Option<Telemetry>,
    pub rejections: Rejections,
    pub sent: Counter,
}

impl TeleopGateway {
    pub fn new(cfg: TeleopConfig) -> Result<Self, ward_proto::IdError> {
        let keys = Keys::new(cfg.site.clone());
        let raw_cmd = keys.robot_cmd(&cfg.robot);
        let cmd_key = if cfg.via_netem {
            keys.netem_up(&raw_cmd).unwrap_or(raw_cmd)
        } else {
            raw_cmd
        };
        let raw_tel = keys.robot_telemetry(&cfg.robot);
        let telemetry_key = if cfg.via_netem {
            keys.netem_down(&raw_tel).unwrap_or(raw_tel)
        } else {
            raw_tel
        };
        Ok(TeleopGateway {
            id: TaskId {
                service: Id::new(SERVICE)?,
                instance: cfg.instance.clone(),
            },
            intent_key: keys.sim_operator(&cfg.robot),
            cmd_key,
            telemetry_key,
            keys,
            cfg,
            last_telemetry: None,
            rejections: Rejections::default(),
            sent: Counter::default(),
        })
    }

    /// Sends one operator action to the robot.
    pub fn submit(&mut self, operator: &str, now_s: f64, action: Action, out: &mut Outbox) {
        let cmd = OperatorCommand {
            robot: self.cfg.robot.clone(),
            operator: operator.to_string(),
            issued_at_s: now_s,
            action,
        };
        out.publish(&self.cmd_key, now_s, &cmd);
        self.sent.inc();
    }
}

impl Task for TeleopGateway {
    fn id(&self) -> &TaskId {
        &self.id
    }

    fn subscriptions(&self) -> Vec<String> {
        let mut s = vec![self.telemetry_key.clone()];
        if self.cfg.scripted {
            s.push(self.intent_key.clone());
        }
        s
    }

    fn on_message(&mut self, key: &str, payload: &[u8], out: &mut Outbox) {
        if key == self.intent_key {
            match decode::<OperatorCommand>(key, payload) {
                Ok(env) => {
                    let c = env.body;
                    self.submit(&c.operator, c.issued_at_s, c.action, out);
                    if self.cfg.lockstep {
                        let tick = (env.stamp_s / self.cfg.tick_s).round().max(0.0) as u64;
                        out.publish(
                            &self.keys.sync(&self.id.service, &self.id.instance),
                            env.stamp_s,
                            &Watermark {
                                service: self.id.service.clone(),
                                instance: self.id.instance.clone(),
                                tick,
                            },
                        );
                    }
                }
                Err(e) => self.rejections.reject(SERVICE, key, &e),
            }
        } else if key == self.telemetry_key {
            match decode::<Telemetry>(&Keys::strip_netem(key), payload) {
                Ok(env) => self.last_telemetry = Some(env.body),
                Err(e) => self.rejections.reject(SERVICE, key, &e),
            }
        } else {
            self.rejections.reject_reason(
                SERVICE,
                key,
                RejectReason::KeyMismatch,
                "unexpected key",
            );
        }
    }
}
