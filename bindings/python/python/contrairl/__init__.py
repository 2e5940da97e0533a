"""contrairl-gpu from Python.

- ``LearnedReward(run_dir)``: the reward a run learned (any of the four methods), for any
  context of its table, targets included, on batches of transitions.
- ``Policy(path)``: a trained policy file (SAC or ARS), deterministic or sampled actions.
- The paper's contexts as Gymnasium envs: ``gymnasium.make("contrairl/HalfCheetah-back-leg-run-forward-v0")``
  after ``import contrairl`` (``contrairl.env_ids()`` lists them).
- ``LearnedRewardWrapper``: a Gymnasium wrapper that gives an agent the learned reward and
  keeps the true one in ``info["original_env_rew"]`` (``contrairl.sb3`` has its SB3 ``VecEnv``
  form).
- ``import_minari`` / ``export_minari``, ``import_imitation`` / ``export_imitation``: demos to
  and from Minari datasets and imitation's trajectory datasets.

The compiled core is ``contrairl._native``; everything runs on the CPU.
"""

from ._native import MAX_EPISODE_STEPS, RustEnv, __version__, contexts, envs
from .gymnasium_envs import context_of_env_id, env_id, env_ids, make_context_env, register_envs
from .imitation_io import export_imitation, import_imitation
from .minari_io import export_minari, import_minari, read_demos
from .policy import Policy
from .reward import LearnedReward, phase_of_step
from .wrappers import LearnedRewardWrapper

register_envs()

__all__ = [
    "MAX_EPISODE_STEPS",
    "LearnedReward",
    "LearnedRewardWrapper",
    "Policy",
    "RustEnv",
    "__version__",
    "context_of_env_id",
    "contexts",
    "env_id",
    "env_ids",
    "envs",
    "export_imitation",
    "export_minari",
    "import_imitation",
    "import_minari",
    "make_context_env",
    "phase_of_step",
    "read_demos",
    "register_envs",
]
