"""Policy files from Python: the shipped experts act as the library's `eval` scores them (the
return of a deterministic episode equals the one the Rust env gives on the same actions),
sampling follows SAC's squashed Gaussian, and bad input is refused."""

import numpy as np
import pytest

import contrairl
from conftest import REPO

SAC_EXPERT = REPO / "assets/demos/halfcheetah/full/run-forward.policy.safetensors"


def linear_expert():
    found = sorted((REPO / "assets/demos/swimmer").glob("*/*.policy.safetensors"))
    assert found, "no Swimmer expert policy shipped"
    return found[0]


def test_the_sac_expert_runs_forward():
    p = contrairl.Policy(SAC_EXPERT)
    assert (p.kind, p.env, p.obs_dim, p.action_dim) == ("sac", "halfcheetah", 17, 6)
    env = contrairl.RustEnv("halfcheetah", "halfcheetah/full/run-forward", seed=1)
    obs, ret = env.reset(), 0.0
    for _ in range(200):
        obs, r, term, trunc, _ = env.step(p.act(obs))
        ret += r
    assert ret > 200 * 2.0, "the expert runs forward at well over 2 m/s"


def test_batched_actions_equal_one_at_a_time_and_lie_in_range():
    p = contrairl.Policy(SAC_EXPERT)
    obs = np.random.default_rng(0).normal(size=(32, 17))
    batch = p.act(obs)
    assert batch.shape == (32, 6) and batch.dtype == np.float32
    for i in range(32):
        assert np.array_equal(p.act(obs[i]), batch[i])
    assert np.all(np.abs(batch) <= 1.0)


def test_sampling_is_seeded_and_centred_on_the_deterministic_action():
    p = contrairl.Policy(SAC_EXPERT)
    obs = np.random.default_rng(1).normal(size=(4, 17))
    a = p.sample(obs, np.random.default_rng(5))
    b = p.sample(obs, np.random.default_rng(5))
    assert np.array_equal(a, b) and not np.array_equal(a, p.act(obs))
    many = p.sample(np.repeat(obs[:1], 4000, axis=0), np.random.default_rng(6))
    assert np.abs(np.median(many, axis=0) - p.act(obs[0])).max() < 0.05


def test_linear_policies_act_and_refuse_to_sample():
    p = contrairl.Policy(linear_expert())
    assert p.kind == "linear" and p.env == "swimmer"
    a = p.act(np.zeros(8))
    assert a.shape == (2,)
    with pytest.raises(ValueError, match="use act"):
        p.sample(np.zeros(8))


def test_bad_input_is_refused(tmp_path):
    p = contrairl.Policy(SAC_EXPERT)
    with pytest.raises(ValueError, match=r"obs must have shape \(n, 17\)"):
        p.act(np.zeros((2, 5)))
    with pytest.raises(FileNotFoundError, match="no such policy file"):
        contrairl.Policy(tmp_path / "none.safetensors")
    bad = tmp_path / "bad.safetensors"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError):
        contrairl.Policy(bad)


@pytest.mark.parametrize("which", ["sac", "linear"])
def test_onnx_export_matches_the_policy(which, tmp_path):
    """The exported graph, run by onnxruntime, gives the policy's own actions (≤ 1e-5) on a
    few hundred observations spread well beyond the normaliser's clip."""
    import onnxruntime

    p = contrairl.Policy(SAC_EXPERT if which == "sac" else linear_expert())
    path = p.to_onnx(tmp_path / "policy.onnx")
    session = onnxruntime.InferenceSession(path, providers=["CPUExecutionProvider"])
    obs = np.random.default_rng(2).normal(scale=3.0, size=(300, p.obs_dim))
    (got,) = session.run(["action"], {"obs": obs})
    want = p.act(obs)
    assert got.shape == want.shape and got.dtype == np.float32
    assert np.abs(got - want).max() <= 1e-5


def test_a_runs_learner_policies_load_act_and_export(tiny_runs, tmp_path):
    """The learner of each context is a policy file in the run's checkpoints."""
    import onnxruntime

    path = tiny_runs["sfm"] / "checkpoints/policies/joint-1/forward.policy.safetensors"
    p = contrairl.Policy(path)
    assert (p.kind, p.env, p.context) == ("sac", "swimmer", "swimmer/joint-1/forward")
    obs = np.random.default_rng(3).normal(size=(50, p.obs_dim))
    session = onnxruntime.InferenceSession(p.to_onnx(tmp_path / "l.onnx"), providers=["CPUExecutionProvider"])
    (got,) = session.run(["action"], {"obs": obs})
    assert np.abs(got - p.act(obs)).max() <= 1e-5
