"""The Gymnasium environments: Gymnasium's own conformance check, and the same episodes as
the sf-train CLI."""

import json
import subprocess

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import sf_gpi  # noqa: F401  (registers the environments)
from conftest import ROOT
from sf_gpi.envs import ReacherVectorEnv

MDP = ROOT / "examples" / "seed.json"
IDS = ["sf_gpi/Reacher-v0", "sf_gpi/ReacherContinuous-v0", "sf_gpi/Tabular-v0"]


def make(env_id, **kw):
    if env_id == "sf_gpi/Tabular-v0":
        kw.setdefault("mdp", str(MDP))
    return gym.make(env_id, **kw)


@pytest.mark.parametrize("env_id", IDS)
def test_check_env(env_id):
    env = make(env_id)
    check_env(env.unwrapped, skip_render_check=True)


def rollout(sf_train, seed):
    out = subprocess.run(
        [sf_train, "reacher", "rollout", "--seed", str(seed), "--policy", "random", "--json"],
        capture_output=True, text=True, check=True,
    )
    return json.loads(out.stdout)


def signs(k):
    return [k // 3 - 1, k % 3 - 1]


@pytest.mark.parametrize("seed", [0, 7, 12345])
@pytest.mark.parametrize("env_id", IDS[:2])
def test_same_episode_as_the_cli(sf_train, env_id, seed):
    """reset(seed) and the CLI's actions give the CLI's states, tips and φ, bit for bit."""
    ref = rollout(sf_train, seed)
    w = np.zeros(12)
    w[5], w[9] = 1.0, -0.5
    env = make(env_id, w=w)
    continuous = env_id.endswith("Continuous-v0")
    _, info = env.reset(seed=seed)
    assert info["state"].tolist() == ref["initial_state"]
    assert len(ref["steps"]) == 100
    for i, s in enumerate(ref["steps"]):
        a = np.array(signs(s["action"]), dtype=np.float32) if continuous else s["action"]
        obs, r, term, trunc, info = env.step(a)
        assert info["state"].tolist() == s["state"], f"step {i}"
        assert info["phi"].tolist() == s["phi"], f"step {i}"
        assert r == float(np.asarray(s["phi"]) @ w)
        th1, th2, w1, w2 = s["state"]
        assert obs.tolist() == [np.cos(th1), np.sin(th1), np.cos(th2), np.sin(th2), w1, w2]
        assert not term
        assert trunc == (i == 99)


def test_w_from_reset_options():
    env = make("sf_gpi/Reacher-v0")
    env.reset(seed=1, options={"w": np.eye(12)[7]})
    _, r, _, _, info = env.step(0)
    assert r == info["phi"][7]
    with pytest.raises(ValueError, match="12 weights"):
        env.reset(options={"w": [1.0, 2.0]})
    with pytest.raises(ValueError, match="NaN"):
        make("sf_gpi/Reacher-v0", w=[float("nan")] * 12)


def test_bad_actions_are_errors():
    env = make("sf_gpi/Reacher-v0")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action 9"):
        env.unwrapped.step(9)
    c = make("sf_gpi/ReacherContinuous-v0").unwrapped
    c.reset(seed=0)
    before = c._sim.state
    with pytest.raises(ValueError, match="elbow"):
        c.step(np.array([0.0, 1.5]))
    with pytest.raises(ValueError, match="shoulder"):
        c.step(np.array([np.nan, 0.0]))
    assert c._sim.state == before  # nothing moved


@pytest.mark.parametrize("continuous", [False, True])
def test_vector_env_equals_single_envs(continuous):
    """n reachers in one Rust call equal n single environments (seeds seed + i, then
    seed + i + n·k after each autoreset), rewards and all."""
    n, seed = 3, 40
    w = np.eye(12)[4]
    vec = gym.make_vec(
        "sf_gpi/ReacherContinuous-v0" if continuous else "sf_gpi/Reacher-v0",
        num_envs=n, vectorization_mode="vector_entry_point", w=w,
    )
    assert isinstance(vec, ReacherVectorEnv)
    singles = [make("sf_gpi/ReacherContinuous-v0" if continuous else "sf_gpi/Reacher-v0", w=w) for _ in range(n)]
    obs, _ = vec.reset(seed=seed)
    episode = [0] * n
    for i, e in enumerate(singles):
        o, _ = e.reset(seed=seed + i)
        assert obs[i].tolist() == o.tolist()
    rng = np.random.default_rng(0)
    ended = [False] * n
    for t in range(230):  # past two autoresets
        acts = rng.integers(0, 9, size=n)
        a = np.array([signs(k) for k in acts], dtype=np.float64) if continuous else acts
        obs, rew, term, trunc, info = vec.step(a)
        for i, e in enumerate(singles):
            if ended[i]:
                episode[i] += 1
                o, _ = e.reset(seed=seed + i + n * episode[i])
                r, tr = 0.0, False
                ended[i] = False
            else:
                o, r, _, tr, _ = e.step(a[i])
                ended[i] = tr
            assert obs[i].tolist() == o.tolist(), (t, i)
            assert rew[i] == r and trunc[i] == tr and not term[i]
    assert episode == [2] * n


def test_tabular_env_follows_the_file():
    """φ is the file's φ(s, a); an episode ends exactly in an absorbing state."""
    spec = json.loads(MDP.read_text())
    env = make("sf_gpi/Tabular-v0", w=spec["train_tasks"][0])
    absorbing = [s for s, row in enumerate(spec["transitions"]) if all(p[s] == 1 for p in row)]
    for seed in range(20):
        s, _ = env.reset(seed=seed)
        assert s not in absorbing
        for _ in range(50):
            a = seed % 2
            s2, r, term, trunc, info = env.step(a)
            assert info["phi"].tolist() == spec["features"][s][a]
            assert spec["transitions"][s][a][s2] > 0
            assert r == float(np.asarray(spec["features"][s][a]) @ np.asarray(spec["train_tasks"][0]))
            assert term == (s2 in absorbing)
            s = s2
            if term:
                break
    # The same file as JSON text, and errors naming the field.
    gym.make("sf_gpi/Tabular-v0", mdp=MDP.read_text())
    with pytest.raises(ValueError, match="transitions"):
        gym.make("sf_gpi/Tabular-v0", mdp='{"gamma": 0.9, "transitions": [], "train_tasks": [[1]]}')
    with pytest.raises(FileNotFoundError):
        gym.make("sf_gpi/Tabular-v0", mdp="/nonexistent/mdp.json")
