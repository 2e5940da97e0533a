//! `Env`: one MuJoCo environment instance with Gymnasium v5 step/reset semantics and an
//! optional context `Task`.

use super::task::{self, Physics};
use super::{assets, Context, ContextTable, EnvKind, RewardTerms, Task, MAX_EPISODE_STEPS};
use crate::mujoco::{Data, Model, ModelError, SimulationError};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use std::sync::Arc;

/// Why an env could not be made or stepped.
#[derive(Debug, thiserror::Error)]
pub enum EnvError {
    #[error(transparent)]
    Model(#[from] ModelError),
    #[error(transparent)]
    Simulation(#[from] SimulationError),
    #[error("action has {got} entries, {env} expects {want}")]
    ActionShape {
        env: EnvKind,
        got: usize,
        want: usize,
    },
    #[error("action contains a non-finite value ({value}) at index {index}")]
    ActionNotFinite { index: usize, value: f32 },
    #[error("the model does not fit {env}: {message}")]
    ModelMismatch { env: EnvKind, message: String },
    #[error("step called after the episode ended; call reset first")]
    EpisodeOver,
}

/// What one `step` returns besides the observation (read it with `Env::obs`).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct StepOutcome {
    pub reward: f64,
    pub terms: RewardTerms,
    /// The MDP ended (fell over): do not bootstrap.
    pub terminated: bool,
    /// The time limit ended the episode: bootstrap from the next state.
    pub truncated: bool,
    pub x_velocity: f64,
    pub y_velocity: f64,
}

/// Which context an env runs, carried with every sample.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub struct ContextTag {
    pub context: usize,
    pub dynamics: usize,
    pub goal: usize,
}

/// One environment instance.
pub struct Env {
    kind: EnvKind,
    task: Task,
    tag: Option<ContextTag>,
    data: Data,
    physics: Physics,
    /// Body whose xy position defines velocity: Ant's torso `xpos` (Gymnasium's `main_body`);
    /// the other envs use `qpos[0..2]`.
    main_body: Option<usize>,
    obs: Vec<f64>,
    action: Vec<f32>,
    rng: ChaCha8Rng,
    t: usize,
    done: bool,
}

impl Env {
    /// Compiles the model of `kind` (embedded MJCF) into a shareable `Model`.
    pub fn load_model(kind: EnvKind) -> Result<Arc<Model>, ModelError> {
        Ok(Arc::new(Model::from_xml_str(
            assets::mjcf(kind),
            &format!("{}.xml", kind.short_name()),
        )?))
    }

    /// The unmodified Gymnasium v5 env.
    pub fn gymnasium(kind: EnvKind, seed: u64) -> Result<Self, EnvError> {
        Self::with_task(kind, Self::load_model(kind)?, Task::gymnasium(), None, seed)
    }

    /// The env of one context of `table`.
    pub fn for_context(
        table: &ContextTable,
        context: &Context,
        model: Arc<Model>,
        seed: u64,
    ) -> Result<Self, EnvError> {
        let task = Task::for_context(table, context, &model)?;
        let tag = ContextTag {
            context: context.id,
            dynamics: context.dynamics,
            goal: context.goal,
        };
        Self::with_task(table.env, model, task, Some(tag), seed)
    }

    /// An env of `kind` on a given model and task, reset with `seed`.
    pub fn with_task(
        kind: EnvKind,
        model: Arc<Model>,
        task: Task,
        tag: Option<ContextTag>,
        seed: u64,
    ) -> Result<Self, EnvError> {
        let obs_dim = task::obs_dim_of(kind, &model);
        if model.nu() != kind.action_dim() || obs_dim != kind.obs_dim() {
            let message = format!(
                "it has {} actuators and gives {obs_dim} observation dims; {} needs {} and {}",
                model.nu(),
                kind.gym_id(),
                kind.action_dim(),
                kind.obs_dim()
            );
            return Err(EnvError::ModelMismatch { env: kind, message });
        }
        let main_body = match kind {
            EnvKind::Ant => Some(model.body_id("torso")?),
            _ => None,
        };
        let mut env = Env {
            kind,
            task,
            tag,
            data: Data::new(model),
            physics: task::physics(kind),
            main_body,
            obs: vec![0.0; kind.obs_dim()],
            action: vec![0.0; kind.action_dim()],
            rng: ChaCha8Rng::seed_from_u64(seed),
            t: 0,
            done: false,
        };
        env.reset()?;
        Ok(env)
    }

    pub fn kind(&self) -> EnvKind {
        self.kind
    }
    pub fn task(&self) -> &Task {
        &self.task
    }
    pub fn tag(&self) -> Option<ContextTag> {
        self.tag
    }
    /// Current observation, shape (obs_dim,).
    pub fn obs(&self) -> &[f64] {
        &self.obs
    }
    /// Steps taken in the current episode.
    pub fn t(&self) -> usize {
        self.t
    }
    /// Duration of one env step, `frame_skip · timestep` (Gymnasium's `dt`).
    pub fn dt(&self) -> f64 {
        self.kind.frame_skip() as f64 * self.data.model().timestep()
    }
    /// The simulation state.
    pub fn data(&self) -> &Data {
        &self.data
    }

    /// Re-seeds the reset-noise generator.
    pub fn seed(&mut self, seed: u64) {
        self.rng = ChaCha8Rng::seed_from_u64(seed);
    }

    /// Gymnasium's reset: `mj_resetData`, then qpos0 + U(−s, s) and the env's qvel noise.
    pub fn reset(&mut self) -> Result<&[f64], EnvError> {
        let model = self.data.model().clone();
        let s = self.physics.reset_noise_scale;
        let qpos: Vec<f64> = model
            .qpos0()
            .iter()
            .map(|q| q + self.rng.gen_range(-s..s))
            .collect();
        let qvel: Vec<f64> = (0..model.nv())
            .map(|_| {
                if self.physics.gaussian_qvel_noise {
                    s * self.rng.sample::<f64, _>(StandardNormal)
                } else {
                    self.rng.gen_range(-s..s)
                }
            })
            .collect();
        self.reset_to(&qpos, &qvel)
    }

    /// Resets to an exact state (used to replay reference rollouts).
    pub fn reset_to(&mut self, qpos: &[f64], qvel: &[f64]) -> Result<&[f64], EnvError> {
        self.data.reset();
        self.data.set_state(qpos, qvel)?;
        task::observe(self.kind, &self.data, &mut self.obs);
        self.t = 0;
        self.done = false;
        Ok(&self.obs)
    }

    fn xy_position(&self) -> (f64, f64) {
        match self.main_body {
            Some(b) => {
                let p = self.data.body_xpos(b);
                (p[0], p[1])
            }
            None => {
                let q = self.data.qpos();
                let y = if self.kind == EnvKind::Swimmer {
                    q[1]
                } else {
                    0.0
                };
                (q[0], y)
            }
        }
    }

    /// One env step: `frame_skip` physics steps on `action`, then `mj_rnePostConstraint`.
    /// Disabled actuators get control 0. Truncation after `MAX_EPISODE_STEPS` is reported
    /// apart from termination.
    pub fn step(&mut self, action: &[f32]) -> Result<StepOutcome, EnvError> {
        if self.done {
            return Err(EnvError::EpisodeOver);
        }
        if action.len() != self.action.len() {
            return Err(EnvError::ActionShape {
                env: self.kind,
                got: action.len(),
                want: self.action.len(),
            });
        }
        if let Some((index, &value)) = action.iter().enumerate().find(|(_, a)| !a.is_finite()) {
            return Err(EnvError::ActionNotFinite { index, value });
        }
        self.action.copy_from_slice(action);
        for &a in &self.task.disabled_actuators {
            self.action[a] = 0.0;
        }
        let before = self.xy_position();
        for (c, a) in self.data.ctrl_mut().iter_mut().zip(&self.action) {
            *c = f64::from(*a);
        }
        if let Err(e) = self.data.step(self.kind.frame_skip()) {
            self.done = true;
            return Err(e.into());
        }
        self.data.rne_post_constraint();
        let after = self.xy_position();
        let dt = self.dt();
        let (vx, vy) = ((after.0 - before.0) / dt, (after.1 - before.1) / dt);
        task::observe(self.kind, &self.data, &mut self.obs);

        let healthy = task::is_healthy(self.kind, &self.data);
        let terms = self.reward_terms(vx, vy, healthy);
        let terminated = task::terminates(self.kind) && !healthy;
        self.t += 1;
        let truncated = !terminated && self.t >= MAX_EPISODE_STEPS;
        self.done = terminated || truncated;
        Ok(StepOutcome {
            reward: terms.total(),
            terms,
            terminated,
            truncated,
            x_velocity: vx,
            y_velocity: vy,
        })
    }

    fn reward_terms(&self, vx: f64, vy: f64, healthy: bool) -> RewardTerms {
        let ctrl = -task::ctrl_cost(self.physics.ctrl_cost_weight, &self.action);
        let survive = if healthy { 1.0 } else { 0.0 };
        match self.kind {
            EnvKind::Ant => RewardTerms {
                forward: self.task.forward_term(vx, vy),
                ctrl,
                contact: -task::ant_contact_cost(&self.data),
                survive,
            },
            EnvKind::Walker2d => RewardTerms {
                forward: self.task.forward_term(vx, vy),
                ctrl,
                contact: 0.0,
                survive,
            },
            EnvKind::HalfCheetah | EnvKind::Swimmer => RewardTerms {
                forward: self.task.forward_term(vx, vy),
                ctrl,
                contact: 0.0,
                survive: 0.0,
            },
            EnvKind::InvertedPendulum => RewardTerms {
                forward: 0.0,
                ctrl: 0.0,
                contact: 0.0,
                survive,
            },
        }
    }
}
