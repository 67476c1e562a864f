//! DDPG (Lillicrap et al. 2016) exactly as the paper uses it (SPEC §4; paper §3, eq. 4–9,
//! Algorithm 1, Table 1), with TD3 refinements (Fujimoto et al. 2018) behind flags.
//!
//! [`DdpgConfig`] ([`crate::config`]) is the one place for the hyperparameters: the learner,
//! the robot's exploration and `ward train` all read it, and each field names its source.
//!
//! Actions are **normalised to [−1, 1]** (the actor's tanh range); the robot agent scales
//! them to physical units. The paper's exploration variance σ²₀ = 40 is "in the paper's
//! units" (cm/s of commanded speed); [`DdpgConfig::action_scale`] says how many paper units
//! one normalised action unit is, so σ₀(normalised) = √40 / action_scale.
//!
//! Exploration (eq. 8–9) is [`crate::exploration`]'s, shared with the robot agent: σ is
//! multiplied by ξ once per environment step (each [`Ddpg::explore`] call).
//!
//! One [`Ddpg::update`] reads, top to bottom, as the equations:
//! 1. sample a minibatch (uniform over the weighted buffer, or by priority: then the
//!    critic's squared errors carry importance weights and set the new priorities);
//! 2. eq. 4: y = r + γ (1 − done) Q'(s', X'(s')) — min over twin targets, optional smoothing;
//! 3. eq. 5: critic step on L = mean (Q(s,a) − y)²;
//! 4. eq. 6: actor step along ∇_θ X(s) · ∇_a Q(s,a)|_{a=X(s)} (backprop through the critic
//!    into its action inputs), every `policy_delay` critic steps;
//! 5. eq. 7: soft update θ' ← (1 − ε) θ' + ε θ of every target net.
//!
//! The update allocates nothing after the first call: batch matrices, caches and gradients
//! live in a workspace that is rebuilt lazily (and skipped by serde).

use crate::adam::Adam;
pub use crate::config::{DdpgConfig, PAPER_NOISE_DECAY, PAPER_SIGMA2_0, UPDATES_PER_TRANSITION};
use crate::exploration::Exploration;
use crate::mlp::{Activation, ForwardCache, Grads, Mlp, Wants};
use crate::policy::PolicyWeights;
use crate::replay::{Batch, ReplayBuffer};
use crate::{check_dim, RlError};
use nalgebra::DMatrix;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

/// The exploration RNG's seed, derived from the DDPG seed (its own stream).
fn exploration_seed(seed: u64) -> u64 {
    seed ^ 0x0E8B_1A7E_0000_0009
}

/// Diagnostics of one update (paper Fig. 6 plots the mean Q).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct UpdateStats {
    /// mean (Q(s,a) − y)² of the (first) critic before its step.
    pub critic_loss: f32,
    /// mean Q(s, a) over the batch.
    pub mean_q: f32,
    /// −mean Q(s, X(s)) when the actor was stepped this update.
    pub actor_loss: Option<f32>,
}

/// Preallocated buffers of an update (not part of a checkpoint).
#[derive(Clone, Debug, Default)]
struct Workspace {
    batch: Option<Batch>,
    sa: DMatrix<f32>,
    s2a2: DMatrix<f32>,
    y: DMatrix<f32>,
    dq: DMatrix<f32>,
    d_act: DMatrix<f32>,
    c_actor_t: ForwardCache,
    c_critic_t: [ForwardCache; 2],
    c_critic: [ForwardCache; 2],
    c_actor: ForwardCache,
    c_pi: ForwardCache,
    g_critic: [Grads; 2],
    g_pi: Grads,
    g_actor: Grads,
    /// Prioritised replay: each column's slot, importance weight and |TD error|.
    slots: Vec<usize>,
    is_w: Vec<f32>,
    td_abs: Vec<f32>,
}

/// Learner state: eval + target nets, optimisers, noise, counters, RNG. Serde = checkpoint.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Ddpg {
    pub cfg: DdpgConfig,
    actor: Mlp,
    actor_target: Mlp,
    critic: Vec<Mlp>,
    critic_target: Vec<Mlp>,
    actor_opt: Adam,
    critic_opt: Vec<Adam>,
    exploration: Exploration,
    env_steps: u64,
    updates: u64,
    rng: ChaCha8Rng,
    #[serde(skip)]
    ws: Workspace,
}

impl Ddpg {
    pub fn new(cfg: DdpgConfig) -> Result<Self, RlError> {
        cfg.validate()?;
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
        let (s, a) = (cfg.state_dim, cfg.action_dim);
        let net = |inp: usize,
                   hidden: &[usize],
                   out: usize,
                   out_act: Activation,
                   rng: &mut ChaCha8Rng| {
            let mut sizes = vec![inp];
            sizes.extend_from_slice(hidden);
            sizes.push(out);
            let mut acts = vec![Activation::Relu; hidden.len()];
            acts.push(out_act);
            Mlp::new(&sizes, &acts, rng)
        };
        let mut actor = net(s, &cfg.actor_hidden, a, Activation::Tanh, &mut rng)?;
        if let Some(limit) = cfg.actor_out_init {
            actor.init_output_layer_uniform(limit, &mut rng);
        }
        let n_critics = if cfg.twin_critics { 2 } else { 1 };
        let mut critic = Vec::new();
        for _ in 0..n_critics {
            // The action enters at the input layer, concatenated after s (paper §3).
            critic.push(net(
                s + a,
                &cfg.critic_hidden,
                1,
                Activation::Identity,
                &mut rng,
            )?);
        }
        Ok(Self {
            actor_opt: Adam::new(actor.num_params(), cfg.adam(cfg.actor_lr)),
            critic_opt: critic
                .iter()
                .map(|c| Adam::new(c.num_params(), cfg.adam(cfg.critic_lr)))
                .collect(),
            actor_target: actor.clone(),
            critic_target: critic.clone(),
            actor,
            critic,
            exploration: Exploration::new(cfg.noise, exploration_seed(cfg.seed)),
            env_steps: 0,
            updates: 0,
            rng,
            ws: Workspace::default(),
            cfg,
        })
    }

    pub fn actor(&self) -> &Mlp {
        &self.actor
    }
    pub fn critics(&self) -> &[Mlp] {
        &self.critic
    }
    /// Current exploration std σ_t (normalised units).
    pub fn sigma(&self) -> f64 {
        self.exploration.sigma()
    }
    pub fn env_steps(&self) -> u64 {
        self.env_steps
    }
    pub fn updates(&self) -> u64 {
        self.updates
    }

    /// Deterministic action X(s) (evaluation and the robot's control tick).
    pub fn act(&self, s: &[f32], out: &mut [f32]) -> Result<(), RlError> {
        self.actor.forward_one(s, out)
    }

    /// Exploration action â ~ N(X(s), σ²) clipped to [−1, 1] (eq. 8), then σ ← ξσ (eq. 9).
    pub fn explore(&mut self, s: &[f32], out: &mut [f32]) -> Result<(), RlError> {
        self.actor.forward_one(s, out)?;
        self.exploration.perturb(out);
        self.env_steps += 1;
        Ok(())
    }

    /// Uniform random action in [−1, 1] for the warm-up phase (counts as an env step).
    pub fn random_action(&mut self, out: &mut [f32]) {
        for o in out.iter_mut() {
            *o = self.rng.random_range(-1.0..=1.0);
        }
        self.env_steps += 1;
    }

    /// The actor as the message the learner streams to robots, naming the
    /// observation layout it reads.
    pub fn policy_weights(&self, version: u64, obs_layout: &str) -> PolicyWeights {
        PolicyWeights::from_mlp(version, obs_layout, &self.actor)
    }

    /// One gradient update from a minibatch of `replay` (steps 1–5 of the module doc).
    pub fn update(&mut self, replay: &mut ReplayBuffer) -> Result<UpdateStats, RlError> {
        let (sd, ad, bsz) = (self.cfg.state_dim, self.cfg.action_dim, self.cfg.batch_size);
        check_dim("replay state_dim", sd, replay.state_dim())?;
        check_dim("replay action_dim", ad, replay.action_dim())?;
        if replay.is_empty() {
            return Err(RlError::NotEnoughSamples { have: 0, need: 1 });
        }
        let cfg = &self.cfg;
        let ws = &mut self.ws;
        if ws.batch.as_ref().map(|b| b.size()) != Some(bsz) {
            ws.batch = Some(Batch::new(sd, ad, bsz));
            ws.sa = DMatrix::zeros(sd + ad, bsz);
            ws.s2a2 = DMatrix::zeros(sd + ad, bsz);
            ws.y = DMatrix::zeros(1, bsz);
            ws.dq = DMatrix::zeros(1, bsz);
            ws.d_act = DMatrix::zeros(ad, bsz);
            ws.slots = vec![0; bsz];
            ws.is_w = vec![1.0; bsz];
            ws.td_abs = vec![0.0; bsz];
        }
        let Some(batch) = ws.batch.as_mut() else {
            unreachable!("batch allocated above")
        };

        // 1. Minibatch: uniform, or by priority with importance weights.
        if let Some(pc) = &cfg.priority {
            replay.enable_priorities();
            let beta = pc.beta(self.updates);
            replay.sample_prioritized_into(batch, beta, &mut ws.slots, &mut ws.is_w)?;
        } else {
            replay.sample_into(batch)?;
        }

        // 2. Eq. 4 target: a' = X'(s') (+ TD3 smoothing), y = r + γ(1 − done) Q'(s', a').
        self.actor_target.forward(&batch.s2, &mut ws.c_actor_t)?;
        ws.s2a2.rows_mut(0, sd).copy_from(&batch.s2);
        ws.s2a2.rows_mut(sd, ad).copy_from(ws.c_actor_t.output());
        if cfg.target_smoothing {
            let c = cfg.target_noise_clip;
            for v in ws.s2a2.rows_mut(sd, ad).iter_mut() {
                let n: f32 = self.rng.sample(StandardNormal);
                *v = (*v + (cfg.target_noise_sigma * n).clamp(-c, c)).clamp(-1.0, 1.0);
            }
        }
        for (k, qt) in self.critic_target.iter().enumerate() {
            qt.forward(&ws.s2a2, &mut ws.c_critic_t[k])?;
        }
        for j in 0..bsz {
            let mut q_next = ws.c_critic_t[0].output()[(0, j)];
            if cfg.twin_critics {
                q_next = q_next.min(ws.c_critic_t[1].output()[(0, j)]);
            }
            ws.y[(0, j)] = batch.r[(0, j)] + cfg.gamma * (1.0 - batch.done[(0, j)]) * q_next;
        }

        // 3. Eq. 5 critic step: L = mean (Q(s,a) − y)², dL/dQ = 2 (Q − y) / B (each term
        //    times its importance weight under prioritised replay).
        ws.sa.rows_mut(0, sd).copy_from(&batch.s);
        ws.sa.rows_mut(sd, ad).copy_from(&batch.a);
        let mut stats = UpdateStats::default();
        for k in 0..self.critic.len() {
            self.critic[k].forward(&ws.sa, &mut ws.c_critic[k])?;
            let q = ws.c_critic[k].output();
            let (mut loss, mut sum_q) = (0.0f32, 0.0f32);
            for j in 0..bsz {
                let e = q[(0, j)] - ws.y[(0, j)];
                loss += e * e;
                sum_q += q[(0, j)];
                // 1 unless prioritised sampling set it.
                ws.dq[(0, j)] = 2.0 * ws.is_w[j] * e / bsz as f32;
                if k == 0 {
                    ws.td_abs[j] = e.abs();
                }
            }
            if k == 0 {
                stats.critic_loss = loss / bsz as f32;
                stats.mean_q = sum_q / bsz as f32;
            }
            self.critic[k].backward_into(
                &ws.c_critic[k],
                &ws.dq,
                &mut ws.g_critic[k],
                Wants::Params,
            )?;
            self.critic[k].adam_step(&mut self.critic_opt[k], &ws.g_critic[k])?;
        }
        if !stats.critic_loss.is_finite() {
            return Err(RlError::NonFinite("critic loss"));
        }
        if let Some(pc) = &cfg.priority {
            replay.update_priorities(&ws.slots, &ws.td_abs, pc);
        }
        self.updates += 1;

        // 4. Eq. 6 actor step (every policy_delay updates): maximise mean Q(s, X(s)), i.e.
        //    L_X = −mean Q; dL/dQ = −1/B, backprop through Q₁ to its action rows (dQ/da),
        //    then through X: ∇_θ X · ∇_a Q.
        if self.updates % cfg.policy_delay as u64 == 0 {
            self.actor.forward(&batch.s, &mut ws.c_actor)?;
            ws.sa.rows_mut(sd, ad).copy_from(ws.c_actor.output());
            self.critic[0].forward(&ws.sa, &mut ws.c_pi)?;
            let mean_q_pi = ws.c_pi.output().mean();
            ws.dq.fill(-1.0 / bsz as f32);
            self.critic[0].backward_into(&ws.c_pi, &ws.dq, &mut ws.g_pi, Wants::Input)?;
            ws.d_act.copy_from(&ws.g_pi.d_input.rows(sd, ad));
            self.actor
                .backward_into(&ws.c_actor, &ws.d_act, &mut ws.g_actor, Wants::Params)?;
            self.actor.adam_step(&mut self.actor_opt, &ws.g_actor)?;
            stats.actor_loss = Some(-mean_q_pi);

            // 5. Eq. 7 soft updates (TD3 also delays these with the actor).
            let eps = cfg.soft_update_eps;
            self.actor_target.soft_update_from(&self.actor, eps)?;
            for (t, e) in self.critic_target.iter_mut().zip(&self.critic) {
                t.soft_update_from(e, eps)?;
            }
        }
        Ok(stats)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::priority::PriorityConfig;
    use crate::replay::Transition;

    fn filled_replay(cfg: &DdpgConfig, n: usize) -> ReplayBuffer {
        let mut rb = ReplayBuffer::new(cfg.state_dim, cfg.action_dim, n, 11).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for _ in 0..n {
            let s: Vec<f32> = (0..cfg.state_dim)
                .map(|_| rng.random_range(-1.0..1.0))
                .collect();
            let a: Vec<f32> = (0..cfg.action_dim)
                .map(|_| rng.random_range(-1.0..1.0))
                .collect();
            let s2: Vec<f32> = (0..cfg.state_dim)
                .map(|_| rng.random_range(-1.0..1.0))
                .collect();
            let r = -a.iter().map(|x| x * x).sum::<f32>();
            rb.push(Transition {
                s: &s,
                a: &a,
                r,
                s2: &s2,
                done: rng.random_bool(0.05),
            })
            .unwrap();
        }
        rb
    }

    #[test]
    fn paper_preset_matches_table1() {
        let c = DdpgConfig::paper(8, 1);
        assert_eq!(
            (c.gamma, c.soft_update_eps, c.noise.decay),
            (0.85, 0.007, 0.9996)
        );
        assert_eq!(
            (c.actor_hidden.clone(), c.critic_hidden.clone()),
            (vec![40, 40], vec![60, 60])
        );
        // σ²₀ = 40 in paper units (cm/s)², i.e. σ₀ = √40 / 100 per normalised unit.
        assert_eq!(c.action_scale, 100.0);
        assert_eq!(c.noise.sigma0, 40f64.sqrt() / 100.0);
        let sigma2_paper = (c.noise.sigma0 * f64::from(c.action_scale)).powi(2);
        assert!((sigma2_paper - 40.0).abs() < 1e-9, "σ²₀ = {sigma2_paper}");
        assert_eq!(c.noise.sigma_min, 0.0, "the paper has no floor");
        let d = Ddpg::new(c).unwrap();
        assert_eq!(d.actor().layer_sizes(), vec![8, 40, 40, 1]);
        assert_eq!(
            d.actor().activations(),
            vec![Activation::Relu, Activation::Relu, Activation::Tanh]
        );
        assert_eq!(d.critics()[0].layer_sizes(), vec![9, 60, 60, 1]);
        assert_eq!(d.critics()[0].activations()[2], Activation::Identity);
    }

    #[test]
    fn the_start_phase_schedule_is_ours_and_checked() {
        let c = DdpgConfig::paper(8, 1);
        let s = c
            .start_noise
            .expect("the default explores the start more widely");
        assert_eq!((s.sigma0, s.decay), (0.4, 0.995));
        assert_eq!(DdpgConfig::pendulum().start_noise, None);
        for bad in [f64::NAN, -0.1, f64::INFINITY] {
            let mut c = c.clone();
            c.start_noise = Some(crate::NoiseSchedule { sigma0: bad, ..s });
            assert!(Ddpg::new(c).is_err(), "start sigma0 {bad} accepted");
        }
        // A config written before the start phase existed reads as without it.
        let mut v = serde_json::to_value(DdpgConfig::paper(8, 1)).unwrap();
        v.as_object_mut().unwrap().remove("start_noise");
        let old: DdpgConfig = serde_json::from_value(v).unwrap();
        assert_eq!(old.start_noise, None);
    }

    #[test]
    fn noise_decays_per_step_as_eq9() {
        let mut d = Ddpg::new(DdpgConfig::paper(2, 1)).unwrap();
        let s0 = d.sigma();
        let mut a = [0.0];
        for _ in 0..1000 {
            d.explore(&[0.1, 0.2], &mut a).unwrap();
            assert!((-1.0..=1.0).contains(&a[0]));
        }
        let expect = s0 * 0.9996f64.powi(1000);
        assert!(
            (d.sigma() - expect).abs() < 1e-5 * s0,
            "{} vs {}",
            d.sigma(),
            expect
        );
    }

    #[test]
    fn deterministic_and_checkpoint_resumes_identically() {
        for (twin, per) in [(false, false), (true, false), (false, true)] {
            let mut cfg = DdpgConfig::paper(4, 2);
            cfg.priority = per.then(PriorityConfig::default);
            cfg.twin_critics = twin;
            cfg.target_smoothing = twin;
            cfg.policy_delay = if twin { 2 } else { 1 };
            let run = |n: usize| {
                let mut d = Ddpg::new(cfg.clone()).unwrap();
                let mut rb = filled_replay(&cfg, 500);
                let mut last = UpdateStats::default();
                for _ in 0..n {
                    last = d.update(&mut rb).unwrap();
                }
                (d, rb, last)
            };
            let (a, _, sa) = run(20);
            let (b, _, sb) = run(20);
            assert_eq!(a.actor().params_flat(), b.actor().params_flat());
            assert_eq!(sa, sb);
            // Checkpoint at 10, resume to 20 == straight 20.
            let (mut c, mut rb, _) = run(10);
            let json = serde_json::to_string(&c).unwrap();
            let rb_json = serde_json::to_string(&rb).unwrap();
            let mut c2: Ddpg = serde_json::from_str(&json).unwrap();
            let mut rb2: ReplayBuffer = serde_json::from_str(&rb_json).unwrap();
            for _ in 0..10 {
                c.update(&mut rb).unwrap();
                c2.update(&mut rb2).unwrap();
            }
            assert_eq!(c2.actor().params_flat(), a.actor().params_flat());
            assert_eq!(c.actor().params_flat(), a.actor().params_flat());
            assert_eq!(c2.critics()[0].params_flat(), a.critics()[0].params_flat());
        }
    }

    #[test]
    fn critic_fits_a_known_q_and_actor_climbs_it() {
        // done = 1 everywhere → y = r = −(a − 0.5)², so Q → −(a−0.5)² and the actor → 0.5;
        // prioritised replay must get there too (its importance weights keep Q unbiased).
        for priority in [None, Some(PriorityConfig::default())] {
            let mut cfg = DdpgConfig::paper(2, 1);
            cfg.batch_size = 64;
            cfg.priority = priority;
            let mut rb = ReplayBuffer::new(2, 1, 2000, 1).unwrap();
            let mut rng = ChaCha8Rng::seed_from_u64(9);
            for _ in 0..2000 {
                let s = [
                    rng.random_range(-1.0..1.0f32),
                    rng.random_range(-1.0..1.0f32),
                ];
                let a = [rng.random_range(-1.0..1.0f32)];
                let r = -(a[0] - 0.5) * (a[0] - 0.5);
                rb.push(Transition {
                    s: &s,
                    a: &a,
                    r,
                    s2: &s,
                    done: true,
                })
                .unwrap();
            }
            let mut d = Ddpg::new(cfg).unwrap();
            let mut st = UpdateStats::default();
            for _ in 0..3000 {
                st = d.update(&mut rb).unwrap();
            }
            assert!(st.critic_loss < 2e-3, "critic loss {}", st.critic_loss);
            let mut a = [0.0];
            d.act(&[0.3, -0.2], &mut a).unwrap();
            assert!((a[0] - 0.5).abs() < 0.1, "actor {}", a[0]);
            assert_eq!(rb.prioritized(), priority.is_some());
        }
    }
}
