import numpy as np
import pytest
import torch

from locomotion import kinematics as K
from locomotion.config import ConfigError
from locomotion.env import WalkerEnvCfg, WalkerVecEnv


def small_env(seed=0, **kw):
    return WalkerVecEnv(WalkerEnvCfg(num_envs=6, num_threads=1, seed=seed, **kw))


def test_shapes_and_groups():
    env = small_env()
    obs = env.get_observations()
    assert obs["policy"].shape == (6, K.ACTOR_OBS_DIM)
    assert obs["critic"].shape[0] == 6 and obs["critic"].shape[1] > K.ACTOR_OBS_DIM
    obs, rew, dones, extras = env.step(torch.zeros(6, 12))
    assert rew.shape == (6,) and dones.shape == (6,)
    assert extras["time_outs"].shape == (6,) and "log" in extras
    with pytest.raises(ValueError, match="shape"):
        env.step(torch.zeros(5, 12))


def test_reset_is_deterministic_with_a_seed():
    gen = torch.Generator().manual_seed(1)
    actions = [torch.randn(6, 12, generator=gen) * 0.3 for _ in range(10)]

    def rollout(seed):
        env = small_env(seed)
        out = [env.get_observations()["critic"].clone()]
        for a in actions:
            out.append(env.step(a)[0]["critic"].clone())
        return torch.stack(out)

    a, b, c = rollout(3), rollout(3), rollout(4)
    assert torch.equal(a, b)
    assert not torch.equal(a, c)


def test_every_reward_term_is_finite():
    env = small_env()
    for _ in range(5):
        env.step(torch.randn(6, 12))
    terms = env.reward_terms()
    assert set(terms) == set(WalkerVecEnv.reward_names())
    for name, value in terms.items():
        assert value.shape == (6,), name
        assert np.all(np.isfinite(value)), name


def test_unknown_reward_term_is_an_error():
    with pytest.raises(ConfigError, match="unknown term"):
        WalkerVecEnv(WalkerEnvCfg(num_envs=2, num_threads=1, reward_scales={"levitation": 1.0}))


def test_unstable_physics_resets_and_counts():
    env = small_env()
    env.state[2, env._qvel_slice] = np.nan
    env.state[4, env._qvel_slice.start + 8] = 1e6
    obs, rew, dones, extras = env.step(torch.zeros(6, 12))
    assert env.instability_resets == 2
    assert extras["log"]["/instability_resets"] == 2.0
    assert bool(dones[2]) and bool(dones[4])
    assert torch.isfinite(obs["policy"]).all() and torch.isfinite(rew).all()
    assert np.isfinite(env.state).all()


def test_gait_clock_trot_pairs_diagonals():
    cmd = np.zeros((1, 12))
    cmd[0, 3] = 0.5  # trot
    ph = K.foot_phases(np.array([0.1]), cmd)[0]  # FR, FL, RR, RL
    assert ph[0] == pytest.approx(ph[3]) and ph[1] == pytest.approx(ph[2])
    assert abs(ph[0] - ph[1]) == pytest.approx(0.5)
    dc = K.desired_contact(np.array([[0.25, 0.75]]))
    assert dc[0, 0] > 0.99 and dc[0, 1] < 0.01


def test_gymnasium_single_env():
    import gymnasium as gym

    import locomotion.gym_env  # noqa: F401  (registers the id)

    env = gym.make("QuartWalker-v0", seed=0)
    obs, info = env.reset(seed=5)
    assert obs.shape == env.observation_space.shape and info["command"].shape == (12,)
    obs2, rew, term, trunc, info = env.step(env.action_space.sample() * 0.0)
    assert np.isfinite(rew) and obs2.dtype == np.float32
    again, _ = env.reset(seed=5)
    np.testing.assert_array_equal(obs, again)
    assert env.render().shape == (240, 320, 3)
