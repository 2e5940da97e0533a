"""Demos to and from Minari, with the real `minari` package and datasets made here (no
downloads): a shipped demo file survives export and import bit for bit; a dataset of episodes
recorded on a Gymnasium context imports and trains an epoch; episodes the demo format cannot
hold are refused with the reason."""

import shutil
import subprocess

import gymnasium
import numpy as np
import pytest

import contrairl
from conftest import REPO, TINY, binary

minari = pytest.importorskip("minari")
CONTEXT = "swimmer/all-joints/backward"


@pytest.fixture(autouse=True)
def local_store(tmp_path, monkeypatch):
    """A Minari store of the test's own."""
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))


def shipped(context):
    _, dynamics, goal = context.split("/")
    return REPO / "assets/demos/swimmer" / dynamics / f"{goal}.npz"


def test_a_shipped_demo_file_round_trips(tmp_path):
    dataset = contrairl.export_minari(shipped(CONTEXT), "swimmer", "contrairl/swimmer-test/expert-v0")
    assert dataset.total_episodes == 5
    path = contrairl.import_minari("contrairl/swimmer-test/expert-v0", CONTEXT, tmp_path / "demos")
    assert path.endswith("all-joints/backward.npz")
    a = contrairl.read_demos(shipped(CONTEXT), "swimmer")
    b = contrairl.read_demos(path, "swimmer")
    assert a["context"] == b["context"] == CONTEXT
    for ta, tb in zip(a["trajectories"], b["trajectories"], strict=True):
        for key in ("obs", "actions", "rewards"):
            assert np.array_equal(ta[key], tb[key]), key
        assert ta["terminated"] == tb["terminated"] is False


def record(context, episodes, policy=None, max_steps=None):
    """A Minari dataset of episodes on the context's Gymnasium env (random actions, or
    ``policy``'s), in Minari's own episode buffers."""
    from minari.data_collector import EpisodeBuffer

    env = gymnasium.make(contrairl.env_id(context), max_episode_steps=max_steps)
    buffers = []
    for k in range(episodes):
        obs, _ = env.reset(seed=k)
        env.action_space.seed(k)
        observations, actions, rewards, terms, truncs = [obs], [], [], [], []
        done = False
        while not done:
            a = policy.act(obs) if policy else env.action_space.sample()
            obs, r, terminated, truncated, _ = env.step(a)
            observations.append(obs)
            actions.append(a)
            rewards.append(r)
            terms.append(terminated)
            truncs.append(truncated)
            done = terminated or truncated
        buffers.append(
            EpisodeBuffer(
                id=k,
                observations=np.stack(observations),
                actions=np.stack(actions),
                rewards=rewards,
                terminations=terms,
                truncations=truncs,
            )
        )
    name = context.replace("/", "-")
    return minari.create_dataset_from_buffers(
        dataset_id=f"test/{name}-{max_steps}/recorded-v0",
        buffer=buffers,
        env=contrairl.env_id(context),
        algorithm_name="test",
    )


def test_a_recorded_dataset_imports_and_trains_an_epoch(tmp_path):
    expert = contrairl.Policy(str(shipped(CONTEXT)).replace(".npz", ".policy.safetensors"))
    dataset = record(CONTEXT, 2, policy=expert)
    demos = tmp_path / "demos"
    shutil.copytree(REPO / "assets/demos/swimmer", demos)
    contrairl.import_minari(dataset, CONTEXT, demos)
    imported = contrairl.read_demos(demos / "all-joints/backward.npz", "swimmer")
    assert len(imported["trajectories"]) == 2
    assert all(len(t["rewards"]) == 1000 for t in imported["trajectories"])
    # the expert's own return on the context, through Minari and back
    ret = float(np.sum(imported["trajectories"][0]["rewards"]))
    assert ret > 0.5 * float(np.mean(np.load(shipped(CONTEXT))["returns"]))
    config = tmp_path / "tiny.toml"
    config.write_text(TINY.replace("epochs = 2", "epochs = 1"))
    out = tmp_path / "run"
    subprocess.run(
        [str(binary()), "train", "--env", "swimmer", "--demos", str(demos), "--config", str(config),
         "--device", "cpu", "--threads", "1", "--out", str(out)],
        check=True, capture_output=True, cwd=tmp_path,
    )
    assert (out / "checkpoints/reward.safetensors").is_file()


def test_episodes_the_format_cannot_hold_are_refused(tmp_path):
    cut = record(CONTEXT, 1, max_steps=50)
    with pytest.raises(ValueError, match="cut at 50 steps without terminating"):
        contrairl.import_minari(cut, CONTEXT, tmp_path)
    other_env = record("halfcheetah/full/run-forward", 1, max_steps=1000)
    with pytest.raises(ValueError, match=r"obs must have shape \(n, 8\)"):
        contrairl.import_minari(other_env, CONTEXT, tmp_path)
    with pytest.raises(KeyError, match="valid contexts"):
        contrairl.import_minari(other_env, "swimmer/no-such/goal", tmp_path)
    assert not any(tmp_path.rglob("*.npz"))
