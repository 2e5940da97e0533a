//! Per-environment Gymnasium v5 semantics: observation, reward terms, health/termination,
//! reset noise; and the context-specific `Task` (disabled actuators, goal) layered on top.

use super::{Context, ContextTable, EnvKind};
use crate::mujoco::{Data, Model, ModelError};

/// What a context changes in an env: disabled actuators (dynamics d) and the rewarded
/// motion (goal g). `Task::gymnasium` is the unmodified v5 task.
#[derive(Clone, Debug, PartialEq)]
pub struct Task {
    /// Actuator indices whose controls are held at 0.
    pub disabled_actuators: Vec<usize>,
    /// Unit xy direction of the rewarded velocity.
    pub direction: [f64; 2],
    /// Target speed v* along `direction` for "walk" goals; `None` rewards the velocity itself.
    pub target_speed: Option<f64>,
}

impl Task {
    /// Gymnasium v5's own task: nothing disabled, reward velocity along +x.
    pub fn gymnasium() -> Self {
        Task {
            disabled_actuators: Vec::new(),
            direction: [1.0, 0.0],
            target_speed: None,
        }
    }

    /// The task of `context`, with its joints resolved to actuator ids of `model`.
    pub fn for_context(
        table: &ContextTable,
        context: &Context,
        model: &Model,
    ) -> Result<Self, ModelError> {
        let dynamics = table.dynamics_of(context);
        let goal = table.goal_of(context);
        let mut disabled = Vec::new();
        for joint in &dynamics.disabled_joints {
            let acts = model.actuators_of_joint(joint)?;
            if acts.is_empty() {
                return Err(ModelError::UnknownName {
                    kind: "actuated joint",
                    name: joint.clone(),
                });
            }
            disabled.extend(acts);
        }
        disabled.sort_unstable();
        disabled.dedup();
        Ok(Task {
            disabled_actuators: disabled,
            direction: goal.direction,
            target_speed: goal.target_speed,
        })
    }

    /// Forward reward term from the xy velocity: v·dir, or v* − |v·dir − v*| for a walk goal.
    pub fn forward_term(&self, vx: f64, vy: f64) -> f64 {
        let v = vx * self.direction[0] + vy * self.direction[1];
        match self.target_speed {
            None => v,
            Some(target) => target - (v - target).abs(),
        }
    }
}

/// The reward terms of one step, signed as Gymnasium's `info` reports them.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct RewardTerms {
    pub forward: f64,
    /// −ctrl_cost (≤ 0).
    pub ctrl: f64,
    /// −contact_cost (≤ 0; Ant only).
    pub contact: f64,
    /// Healthy / survive reward.
    pub survive: f64,
}

impl RewardTerms {
    /// Total reward, summed in Gymnasium's order: (forward + healthy) − (ctrl + contact).
    pub fn total(&self) -> f64 {
        (self.forward + self.survive) - (-self.ctrl + -self.contact)
    }
}

/// Gymnasium v5 constants per env (default constructor arguments).
pub(super) struct Physics {
    pub ctrl_cost_weight: f64,
    pub reset_noise_scale: f64,
    /// `true`: qvel noise is `scale · N(0,1)` (Ant, HalfCheetah); `false`: uniform ±scale.
    pub gaussian_qvel_noise: bool,
}

pub(super) fn physics(kind: EnvKind) -> Physics {
    match kind {
        EnvKind::Ant => Physics {
            ctrl_cost_weight: 0.5,
            reset_noise_scale: 0.1,
            gaussian_qvel_noise: true,
        },
        EnvKind::HalfCheetah => Physics {
            ctrl_cost_weight: 0.1,
            reset_noise_scale: 0.1,
            gaussian_qvel_noise: true,
        },
        EnvKind::Walker2d => Physics {
            ctrl_cost_weight: 1e-3,
            reset_noise_scale: 5e-3,
            gaussian_qvel_noise: false,
        },
        EnvKind::Swimmer => Physics {
            ctrl_cost_weight: 1e-4,
            reset_noise_scale: 0.1,
            gaussian_qvel_noise: false,
        },
        EnvKind::InvertedPendulum => Physics {
            ctrl_cost_weight: 0.0,
            reset_noise_scale: 0.01,
            gaussian_qvel_noise: false,
        },
    }
}

const ANT_CONTACT_COST_WEIGHT: f64 = 5e-4;
const ANT_CONTACT_FORCE_RANGE: (f64, f64) = (-1.0, 1.0);
const ANT_HEALTHY_Z: (f64, f64) = (0.2, 1.0);
const WALKER_HEALTHY_Z: (f64, f64) = (0.8, 2.0);
const WALKER_HEALTHY_ANGLE: (f64, f64) = (-1.0, 1.0);
const WALKER_QVEL_CLIP: f64 = 10.0;
const PENDULUM_MAX_ANGLE: f64 = 0.2;

/// Leading qpos entries left out of the observation (the root x, or x and y).
fn skipped_qpos(kind: EnvKind) -> usize {
    match kind {
        EnvKind::Ant | EnvKind::Swimmer => 2,
        EnvKind::HalfCheetah | EnvKind::Walker2d => 1,
        EnvKind::InvertedPendulum => 0,
    }
}

/// Observation size that `observe` produces on `model` (equals `kind.obs_dim()` for ours).
pub(super) fn obs_dim_of(kind: EnvKind, model: &Model) -> usize {
    let contact = if kind == EnvKind::Ant {
        6 * (model.nbody() - 1)
    } else {
        0
    };
    (model.nq() - skipped_qpos(kind).min(model.nq())) + model.nv() + contact
}

/// Writes the v5 observation of `data` into `out` (length `kind.obs_dim()`).
pub(super) fn observe(kind: EnvKind, data: &Data, out: &mut [f64]) {
    let (qpos, qvel) = (data.qpos(), data.qvel());
    let skip = skipped_qpos(kind);
    let np = qpos.len() - skip;
    out[..np].copy_from_slice(&qpos[skip..]);
    let vel = &mut out[np..np + qvel.len()];
    vel.copy_from_slice(qvel);
    if kind == EnvKind::Walker2d {
        vel.iter_mut()
            .for_each(|v| *v = v.clamp(-WALKER_QVEL_CLIP, WALKER_QVEL_CLIP));
    }
    if kind == EnvKind::Ant {
        // cfrc_ext of bodies 1.. (the world body excluded), clipped to the contact force range.
        let forces = &data.cfrc_ext()[6..];
        let dst = &mut out[np + qvel.len()..];
        for (d, f) in dst.iter_mut().zip(forces) {
            *d = f.clamp(ANT_CONTACT_FORCE_RANGE.0, ANT_CONTACT_FORCE_RANGE.1);
        }
    }
}

/// Gymnasium's `is_healthy` (always true for envs without a health rule).
pub(super) fn is_healthy(kind: EnvKind, data: &Data) -> bool {
    let qpos = data.qpos();
    match kind {
        EnvKind::Ant => {
            let finite = qpos.iter().chain(data.qvel()).all(|v| v.is_finite());
            finite && ANT_HEALTHY_Z.0 <= qpos[2] && qpos[2] <= ANT_HEALTHY_Z.1
        }
        EnvKind::Walker2d => {
            let (z, angle) = (qpos[1], qpos[2]);
            WALKER_HEALTHY_Z.0 < z
                && z < WALKER_HEALTHY_Z.1
                && WALKER_HEALTHY_ANGLE.0 < angle
                && angle < WALKER_HEALTHY_ANGLE.1
        }
        EnvKind::InvertedPendulum => {
            qpos.iter().chain(data.qvel()).all(|v| v.is_finite())
                && qpos[1].abs() <= PENDULUM_MAX_ANGLE
        }
        EnvKind::HalfCheetah | EnvKind::Swimmer => true,
    }
}

/// Whether an unhealthy state ends the episode (`terminate_when_unhealthy`).
pub(super) fn terminates(kind: EnvKind) -> bool {
    matches!(
        kind,
        EnvKind::Ant | EnvKind::Walker2d | EnvKind::InvertedPendulum
    )
}

/// Ctrl cost as Gymnasium computes it: `w · sum(square(action))` with a float32 action,
/// so the sum of squares is taken in f32.
pub(super) fn ctrl_cost(weight: f64, action: &[f32]) -> f64 {
    let sum_sq: f32 = action.iter().map(|a| a * a).sum();
    (weight as f32 * sum_sq) as f64
}

/// Ant's contact cost over all bodies' clipped `cfrc_ext`.
pub(super) fn ant_contact_cost(data: &Data) -> f64 {
    let sum_sq: f64 = data
        .cfrc_ext()
        .iter()
        .map(|f| {
            f.clamp(ANT_CONTACT_FORCE_RANGE.0, ANT_CONTACT_FORCE_RANGE.1)
                .powi(2)
        })
        .sum();
    ANT_CONTACT_COST_WEIGHT * sum_sq
}
