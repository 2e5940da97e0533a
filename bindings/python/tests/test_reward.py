"""The learned reward in Python is the Rust reward: for every method, the learned return of
the probe's expert episodes that training itself wrote (`probe.jsonl`, computed in the Rust
run) is recomputed from the demo files through `LearnedReward`; and bad input is refused
with an error that says what is wrong."""

import json

import numpy as np
import pytest

import contrairl
from conftest import METHODS, REPO

# the probe sums float32 rewards in float64 in the same order: equal but for the order of
# nothing; a relative tolerance of 1e-6 is there only for a platform whose sum differs
RETURN_RTOL = 1e-6


def probe_expert_returns(run):
    """(context, k-th expert episode of that context) -> learned return, from probe.jsonl."""
    out, seen = {}, {}
    for line in (run / "probe.jsonl").read_text().splitlines():
        e = json.loads(line)
        if e["behaviour"] != "expert":
            continue
        k = seen.get(e["context"], 0)
        seen[e["context"]] = k + 1
        out[(e["context"], k)] = e["learned_return"]
    return out


def demo_trajectories(context):
    """The obs `(T+1, obs_dim)` of each trajectory of a shipped Swimmer demo file."""
    _, dynamics, goal = context.split("/")
    d = np.load(REPO / "assets/demos/swimmer" / dynamics / f"{goal}.npz")
    return [d["obs"][d["episode"] == k] for k in range(len(d["lengths"]))]


@pytest.mark.parametrize("method", METHODS)
def test_python_reward_equals_the_runs_own(tiny_runs, method):
    reward = contrairl.LearnedReward(tiny_runs[method], method=method)
    assert reward.method == method and reward.env == "swimmer" and reward.epoch == 2
    expected = probe_expert_returns(tiny_runs[method])
    assert expected, "the probe scored no expert episodes"
    splits = {c["name"]: c["split"] for c in contrairl.contexts("swimmer")}
    for (context, k), learned_return in expected.items():
        # the probe's expert episodes: for a target context the held-out ones (all but 0)
        skip = 1 if splits[context] == "target" else 0
        obs = demo_trajectories(context)[skip + k]
        r = reward.trajectory(context, obs)
        assert r.dtype == np.float32 and r.shape == (obs.shape[0] - 1,)
        got = float(np.sum(r.astype(np.float64)))
        assert got == pytest.approx(learned_return, rel=RETURN_RTOL, abs=1e-9), (context, k)


def test_the_reward_depends_on_the_context(tiny_runs):
    reward = contrairl.LearnedReward(tiny_runs["contrairl"])
    obs = demo_trajectories(reward.contexts[0])[0]
    a = reward.trajectory(reward.contexts[0], obs)
    b = reward.trajectory(reward.contexts[-1], obs)
    assert not np.array_equal(a, b)


def test_shift_and_single_transitions(tiny_runs):
    reward = contrairl.LearnedReward(tiny_runs["contrairl"])
    c = reward.contexts[0]
    obs = demo_trajectories(c)[0]
    batch = reward.reward(c, obs[:-1], obs[1:], contrairl.phase_of_step(np.arange(1, len(obs))))
    one = reward.reward(c, obs[3], obs[4], contrairl.phase_of_step(4))
    assert one.shape == (1,) and one[0] == batch[3]
    shifted = reward.reward(c, obs[3], obs[4], contrairl.phase_of_step(4), add_shift=True)
    assert shifted[0] == one[0] + np.float32(reward.shift)


def test_bad_input_is_refused_with_what_to_do(tiny_runs, tmp_path):
    reward = contrairl.LearnedReward(tiny_runs["sfm"])
    c = reward.contexts[0]
    x = np.zeros((3, reward.obs_dim))
    with pytest.raises(ValueError, match=r"obs must have shape \(n, 8\)"):
        reward.reward(c, np.zeros((3, 5)), x, np.zeros(3))
    with pytest.raises(ValueError, match="next_obs has 2"):
        reward.reward(c, x, x[:2], np.zeros(3))
    with pytest.raises(ValueError, match=r"next_phase must lie in \[0, 1\]"):
        reward.reward(c, x, x, np.full(3, 2.0))
    with pytest.raises(KeyError, match="valid contexts"):
        reward.reward("swimmer/no-such/goal", x, x, np.zeros(3))
    with pytest.raises(ValueError, match="is a sfm run, not c-airl"):
        contrairl.LearnedReward(tiny_runs["sfm"], method="c-airl")
    with pytest.raises(FileNotFoundError, match="no such run directory"):
        contrairl.LearnedReward(tmp_path / "missing")
    with pytest.raises(ValueError, match="run.toml"):
        contrairl.LearnedReward(tmp_path)
