//! Saving and restoring the whole training state of M SAC agents (networks, optimiser
//! moments, entropy coefficients, replay buffers, observation statistics), so an interrupted
//! run continues exactly where it stopped.

use crate::data::checkpoint::{Borrowed, Checkpoint, Tensor};
use crate::engine::Backend;

use crate::algo::params::{load_adam, put, save_adam, take};

use super::obs_norm::ObsNorm;
use super::trainer::SacTrainer;
use super::update::Sac;

impl<B: Backend> Sac<B> {
    /// Writes every learned quantity under `prefix`.
    pub fn save_state(&self, b: &B, ck: &mut Checkpoint, prefix: &str) -> anyhow::Result<()> {
        put(ck, format!("{prefix}actor"), &b.read(&self.actor.params)?);
        put(ck, format!("{prefix}critic"), &b.read(&self.critic.params)?);
        put(
            ck,
            format!("{prefix}critic_target"),
            &b.read(&self.critic_target.params)?,
        );
        save_adam(b, ck, &format!("{prefix}actor_opt"), &self.actor_opt)?;
        save_adam(b, ck, &format!("{prefix}critic_opt"), &self.critic_opt)?;
        put(ck, format!("{prefix}log_alpha"), &self.log_alpha(b)?);
        ck.insert(
            &format!("{prefix}alpha_opt"),
            Tensor::f64(&[self.models, 3], self.entropy.adam_rows(b)?),
        );
        ck.meta(&format!("{prefix}updates"), self.updates);
        Ok(())
    }

    /// Restores what [`Sac::save_state`] wrote (same config and number of agents).
    pub fn load_state(&mut self, b: &B, ck: &Checkpoint, prefix: &str) -> anyhow::Result<()> {
        let n = |buf: &B::Buf| b.len(buf);
        let actor = take(ck, &format!("{prefix}actor"), n(&self.actor.params))?;
        b.write(&mut self.actor.params, &actor)?;
        let critic = take(ck, &format!("{prefix}critic"), n(&self.critic.params))?;
        b.write(&mut self.critic.params, &critic)?;
        let target = take(
            ck,
            &format!("{prefix}critic_target"),
            n(&self.critic_target.params),
        )?;
        b.write(&mut self.critic_target.params, &target)?;
        let meta_u32 = |key: String| -> anyhow::Result<u32> { Ok(ck.get_meta(&key)?.parse()?) };
        let p = |name: &str| format!("{prefix}{name}");
        load_adam(b, ck, &p("actor_opt"), actor.len(), &mut self.actor_opt)?;
        load_adam(b, ck, &p("critic_opt"), critic.len(), &mut self.critic_opt)?;
        let log_alpha = take(ck, &format!("{prefix}log_alpha"), self.models)?;
        let alpha = ck.tensor(&format!("{prefix}alpha_opt"), &[self.models, 3])?;
        self.entropy.restore(b, &log_alpha, &alpha)?;
        self.updates = meta_u32(format!("{prefix}updates"))?;
        Ok(())
    }
}

impl<B: Backend> SacTrainer<B> {
    /// Writes the agents and observation statistics under `prefix` into `ck`, and returns
    /// the replay buffers borrowed, for [`Checkpoint::save_with`] to write without a copy.
    pub fn save_state<'a>(
        &'a self,
        b: &B,
        ck: &mut Checkpoint,
        prefix: &str,
    ) -> anyhow::Result<Vec<Borrowed<'a>>> {
        self.sac.save_state(b, ck, prefix)?;
        for (k, n) in self.obs_norm.iter().enumerate() {
            let mut v = n.mean.clone();
            v.extend(&n.var);
            v.push(n.count);
            ck.insert(&format!("{prefix}obs_norm.{k}"), Tensor::f64(&[v.len()], v));
        }
        Ok(self.env_loop.save_state(ck, prefix))
    }

    /// Restores what [`SacTrainer::save_state`] wrote. The envs are not part of the state:
    /// the caller restarts their episodes (see [`SacTrainer::restart_episodes`]).
    pub fn load_state(&mut self, b: &B, ck: &Checkpoint, prefix: &str) -> anyhow::Result<()> {
        self.sac.load_state(b, ck, prefix)?;
        self.env_loop
            .load_state(ck, prefix, self.sac.config.buffer_size)?;
        let o = self.sac.obs_dim;
        for k in 0..self.models() {
            let v = ck.tensor(&format!("{prefix}obs_norm.{k}"), &[2 * o + 1])?;
            let old = &self.obs_norm[k];
            self.obs_norm[k] = ObsNorm {
                mean: v[..o].to_vec(),
                var: v[o..2 * o].to_vec(),
                count: v[2 * o],
                clip: old.clip,
                enabled: old.enabled,
            };
        }
        Ok(())
    }
}
