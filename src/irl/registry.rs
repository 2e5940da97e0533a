//! The one file that names every method's model: a method's name becomes its
//! [`RewardModel`], built from its own config section and the run's [`MethodContext`], and a
//! config gains the section a method trains with. Adding a method means a folder in
//! [`crate::irl::methods`], its section in [`TrainConfig`], and a line in each match here.

use crate::engine::Backend;
use crate::envs::ContextTable;
use crate::irl::config::TrainConfig;
use crate::irl::method::{Method, MethodContext, RewardModel};
use crate::irl::methods::{c_airl, contrairl, sfm, trairl};
use crate::irl::protocol::ExpertPool;

/// The model of `method` for the contexts of `table`, its inference passes sized to the SAC
/// batch of all agents; `pool` (training) lets it start from the expert data (ConTraIRL:
/// the first phase centroids); without it (loading a trained reward) the checkpoint
/// supplies that state. A method's absent section means its defaults.
pub fn build<'a, B: Backend + 'a>(
    method: Method,
    b: &B,
    config: &TrainConfig,
    table: &ContextTable,
    pool: Option<&ExpertPool>,
) -> anyhow::Result<Box<dyn RewardModel<B> + 'a>> {
    let ctx = MethodContext {
        table,
        pool,
        seed: config.run.seed,
        target_subset: config.run.target_subset,
        policy_batch: config.policy.batch_size,
        gamma: config.policy.gamma,
    };
    Ok(match method {
        Method::Contrairl => Box::new(contrairl::build(b, &config.encoder, &ctx)?),
        Method::CAirl => Box::new(c_airl::CAirl::new(
            b,
            &config.c_airl.clone().unwrap_or_default(),
            &ctx,
        )?),
        Method::Trairl => Box::new(trairl::Trairl::new(
            b,
            &config.trairl.clone().unwrap_or_default(),
            &ctx,
        )?),
        Method::Sfm => Box::new(sfm::Sfm::new(
            b,
            &config.sfm.clone().unwrap_or_default(),
            &ctx,
        )?),
    })
}

/// Adds `method`'s section with its defaults where the config has none, so that the run's
/// config.toml records every value of the section the method trains with.
pub fn add_method_section(config: &mut TrainConfig, method: Method) {
    match method {
        Method::CAirl => {
            config.c_airl.get_or_insert_with(Default::default);
        }
        Method::Trairl => {
            config.trairl.get_or_insert_with(Default::default);
        }
        Method::Sfm => {
            config.sfm.get_or_insert_with(Default::default);
        }
        Method::Contrairl => {}
    }
}

/// A run's reading and reward-learning budget in a few words (its method section's, or
/// ConTraIRL's `[encoder]`), for a report row; every method trains SAC with `[policy]`
/// unless it says otherwise.
pub fn reading(method: Method, config: &TrainConfig) -> String {
    match method {
        Method::Contrairl => config.encoder.reading(),
        Method::CAirl => config.c_airl.clone().unwrap_or_default().reading(),
        Method::Trairl => config.trairl.clone().unwrap_or_default().reading(),
        Method::Sfm => config.sfm.clone().unwrap_or_default().reading(),
    }
}
