"""The Gymnasium contexts replay the library's envs exactly: from the same state and on the
same actions, observations bit for bit, terminations and truncations equal, rewards equal
up to the order of the float32 control-cost sum (NumPy's against a sequential one)."""

import gymnasium
import numpy as np
import pytest

import contrairl

ALL_CONTEXTS = [c["name"] for env in contrairl.envs() for c in contrairl.contexts(env)]
# the float32 sum of squared actions in another order: a few ulps of the control cost
REWARD_TOLERANCE = 1e-5


def replay(context: str, steps: int, seed: int):
    """Steps the Gymnasium id of `context` and the library's env side by side from the
    Gymnasium reset's state; returns the largest obs and reward differences and the steps."""
    env = gymnasium.make(contrairl.env_id(context))
    obs, _ = env.reset(seed=seed)
    sim = env.unwrapped.data
    rust = contrairl.RustEnv(context.split("/")[0], context)
    rust_obs = rust.reset_to(sim.qpos.copy(), sim.qvel.copy())
    assert np.array_equal(obs, rust_obs), "reset observations differ"
    rng = np.random.default_rng(seed)
    worst_obs, worst_reward = 0.0, 0.0
    low, high = env.action_space.low, env.action_space.high
    for t in range(steps):
        a = rng.uniform(low, high).astype(np.float32)
        obs, reward, term, trunc, info = env.step(a)
        r_obs, r_reward, r_term, r_trunc, r_info = rust.step(a)
        worst_obs = max(worst_obs, float(np.abs(obs - r_obs).max()))
        worst_reward = max(worst_reward, abs(reward - r_reward))
        assert (term, trunc) == (r_term, r_trunc), f"step {t}: episode ends differ"
        assert info["reward_forward"] == r_info["reward_forward"], f"step {t}: forward term"
        if term or trunc:
            break
    return worst_obs, worst_reward, t + 1


@pytest.mark.parametrize("context", ALL_CONTEXTS)
def test_every_context_replays_the_library_env(context):
    worst_obs, worst_reward, _ = replay(context, steps=100, seed=7)
    assert worst_obs == 0.0
    assert worst_reward <= REWARD_TOLERANCE


def test_a_whole_episode_to_the_time_limit():
    worst_obs, worst_reward, steps = replay("halfcheetah/back-leg/run-forward", 1000, seed=3)
    assert steps == 1000
    assert worst_obs == 0.0
    assert worst_reward <= REWARD_TOLERANCE


def test_the_context_changes_the_task():
    """Disabled actuators get no control and the goal is the context's: running backward
    pays in `run-backward` what it costs in `run-forward`."""
    info = {c["name"]: c for c in contrairl.contexts("halfcheetah")}
    back = info["halfcheetah/back-leg/run-forward"]
    assert back["disabled_actuators"], "back-leg disables actuators"
    fwd = gymnasium.make(contrairl.env_id("halfcheetah/full/run-forward"))
    bwd = gymnasium.make(contrairl.env_id("halfcheetah/full/run-backward"))
    fwd.reset(seed=0)
    bwd.reset(seed=0)
    a = np.full(6, 0.5, dtype=np.float32)
    _, _, _, _, i_f = fwd.step(a)
    _, _, _, _, i_b = bwd.step(a)
    assert i_f["x_velocity"] == i_b["x_velocity"]
    assert i_f["reward_forward"] == -i_b["reward_forward"]


def test_ids_round_trip_and_unknown_names_say_what_exists():
    ids = contrairl.env_ids()
    assert len(ids) == len(ALL_CONTEXTS) == len(set(ids))
    assert contrairl.env_id("halfcheetah/back-leg/run-forward") == (
        "contrairl/HalfCheetah-back-leg-run-forward-v0"
    )
    for context in ALL_CONTEXTS:
        assert contrairl.context_of_env_id(contrairl.env_id(context)) == context
    with pytest.raises(KeyError, match="contexts look like"):
        contrairl.env_id("halfcheetah/no-such/goal")
    with pytest.raises(KeyError, match="valid contexts"):
        contrairl.RustEnv("halfcheetah", "halfcheetah/no-such/goal")
    with pytest.raises(KeyError):
        contrairl.contexts("pong")
    rust = contrairl.RustEnv("halfcheetah")
    with pytest.raises(ValueError, match=r"action must have shape \(6,\)"):
        rust.step(np.zeros(5))
