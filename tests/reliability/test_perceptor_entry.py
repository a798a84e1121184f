"""Perceptor entry points (issue 24): strict configs, one key, checkpoint_dir checked before
work, and the non-finite stop of the training loops keeping the last good checkpoint."""

from __future__ import annotations

import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from benchmarks.suites._reliability_cases import _Bandit as Bandit
from benchmarks.suites._reliability_cases import _free_network
from jaxabs import perceptor as pc
from jaxabs.perceptor._checks import stop_if_nonfinite

SMALL = dict(num_episodes=4, episode_length=1, hidden=8, chunk_size=1)


def Free():  # noqa: N802 - a fast network, as in the reliability suite
    return _free_network()


def test_nonfinite_loss_stops_training_and_keeps_the_last_good_checkpoint(tmp_path):
    # A step size of 1e37 throws the action to ~1e37 after one update: the next reward
    # -(a - 1)^2 overflows, so the loss turns non-finite mid-run.
    cfg = pc.TrainConfig(iterations=5, checkpoint_dir=str(tmp_path), checkpoint_every=1,
                         learning_rate=1e37, **SMALL)
    with pytest.raises(ValueError, match=r"train: training diverged: the (loss|grad norm) "
                       r"became (nan|inf|-inf) in iteration (\d); training stopped, last good "
                       r"checkpoint kept: .*ckpt_(\d)\.msgpack") as e:
        pc.train(Bandit(), None, symbols=pc.GaussianSymbols(1), key=jax.random.key(0),
                 config=cfg, network=Free())
    bad = int(re.search(r"in iteration (\d)", str(e.value)).group(1))
    kept = sorted(int(p.stem[5:]) for p in tmp_path.glob("ckpt_*.msgpack"))
    assert bad >= 2 and kept == list(range(1, bad))  # nothing written from the bad chunk on
    assert f"ckpt_{bad - 1}.msgpack" in str(e.value)


def test_ppo_stops_on_nonfinite_loss():
    cfg = pc.PPOConfig(iterations=2, num_episodes=4, episode_length=1, minibatches=1, epochs=1,
                       hidden=8, chunk_size=1)
    with pytest.raises(ValueError, match=r"train_ppo: training diverged: the loss became "
                       r"(nan|inf) in iteration 1; training stopped \(no checkpoint written\)"):
        pc.train_ppo(Bandit(bad=jnp.inf), None, key=jax.random.key(0), config=cfg)


def test_stop_if_nonfinite_checks_grad_norm_and_parameters():
    class S:
        params = {"w": np.ones(2, np.float32)}

    stop_if_nonfinite("f", 10, S(), {"loss": np.ones(5), "grad_norm": np.ones(5)})
    with pytest.raises(ValueError, match=r"f: training diverged: the grad norm became inf in "
                       r"iteration 8"):
        stop_if_nonfinite("f", 10, S(), {"loss": np.ones(5),
                                         "grad_norm": np.array([1, 1, np.inf, 1, np.nan])})
    S.params = {"w": np.array([1.0, np.nan], np.float32)}
    with pytest.raises(ValueError, match=r"the parameters became non-finite by iteration 10; "
                       r"training stopped, last good checkpoint kept: c"):
        stop_if_nonfinite("f", 10, S(), {"loss": np.ones(5)}, kept="c")


def test_unusable_checkpoint_dir_fails_before_any_work(tmp_path):
    (tmp_path / "file").write_text("x")
    calls = []

    def program(s):
        calls.append(1)
        return s

    cfg = pc.TrainConfig(iterations=1, checkpoint_dir=str(tmp_path / "file"), **SMALL)
    with pytest.raises(ValueError, match=r"train: `config.checkpoint_dir` must be a directory, "
                       r"got .*which is an existing file"):
        pc.train(Bandit(), program, symbols=pc.GaussianSymbols(1), key=jax.random.key(0),
                 config=cfg)
    with pytest.raises(TypeError, match=r"TrainConfig: `checkpoint_dir` must be a directory"):
        pc.TrainConfig(checkpoint_dir=3)


@pytest.mark.parametrize("kw,exc,msg", [
    ({"iterations": "2"}, TypeError, r"`iterations` must be an int, got str '2'"),
    ({"iterations": 2.0}, TypeError, r"`iterations` must be an int \(a float is never"),
    ({"num_episodes": True}, TypeError, r"`num_episodes` must be an int, not a bool"),
    ({"learning_rate": "1e-3"}, TypeError, r"`learning_rate` must be a real number, got str"),
    ({"gamma": float("nan")}, ValueError, r"`gamma` must be a finite real number"),
    ({"autoencode": 1}, TypeError, r"`autoencode` must be a bool"),
    ({"verbose": "yes"}, TypeError, r"`verbose` must be a bool"),
])
def test_train_config_is_strict(kw, exc, msg):
    with pytest.raises(exc, match=r"TrainConfig: " + msg):
        pc.TrainConfig(**kw)


@pytest.mark.parametrize("kw,exc,msg", [
    ({"learning_rate": "x"}, TypeError, r"`learning_rate` must be a real number"),
    ({"gae_lambda": 1.5}, ValueError, r"`gae_lambda` must be a real number >= 0 and <= 1"),
    ({"clip_eps": 0.0}, ValueError, r"`clip_eps` must be a real number > 0"),
    ({"ent_coef": float("inf")}, ValueError, r"`ent_coef` must be a finite"),
    ({"epochs": True}, TypeError, r"`epochs` must be an int, not a bool"),
    ({"num_actions": 0}, ValueError, r"`num_actions` must be an int >= 1"),
])
def test_ppo_config_is_strict(kw, exc, msg):
    with pytest.raises(exc, match=r"PPOConfig: " + msg):
        pc.PPOConfig(**kw)


def test_symbol_spaces_envs_and_keys_are_strict():
    with pytest.raises(ValueError, match="GaussianSymbols: `dim` must be a positive int"):
        pc.GaussianSymbols(True)
    with pytest.raises(ValueError, match="`init_log_std` must be a finite"):
        pc.GaussianSymbols(2, init_log_std=float("nan"))
    with pytest.raises(TypeError, match="CategoricalSymbols: `sizes` must be an int or a tuple"):
        pc.CategoricalSymbols("3")
    with pytest.raises(ValueError, match="CategoricalSymbols: `sizes` must be ints >= 2"):
        pc.CategoricalSymbols((True, 3))
    with pytest.raises(TypeError, match=r"GridWorld: `pick_prob` must be a real number, got str"):
        pc.envs.GridWorld(pick_prob="0.5")
    with pytest.raises(ValueError, match="GridWorld: `max_steps` must be a positive int"):
        pc.envs.GridWorld(max_steps=True)
    with pytest.raises(TypeError, match=r"Pong: `config.size` must be an int \(a float"):
        pc.envs.Pong(pc.envs.PongConfig(size=32.0))
    with pytest.raises(ValueError, match=r"Pong: `config.ball_speed` must be a finite"):
        pc.envs.Pong(pc.envs.PongConfig(ball_speed=float("nan")))
    with pytest.raises(ValueError, match=r"train: `key` must be one PRNG key, not a batch"):
        pc.train(Bandit(), None, symbols=pc.GaussianSymbols(1),
                 key=jax.random.split(jax.random.key(0), 2), config=pc.TrainConfig(**SMALL))
    with pytest.raises(ValueError, match=r"train_ppo: `key` must be one PRNG key, not a batch"):
        pc.train_ppo(Bandit(), None, key=jax.random.split(jax.random.PRNGKey(0), 2))


def test_train_stacked_checks_program_key_and_env_first():
    cfg = pc.StackedConfig()
    with pytest.raises(TypeError, match=r"train_stacked: `program` must be callable or None"):
        pc.train_stacked(Bandit(), 3, key=jax.random.key(0), config=cfg)
    with pytest.raises(ValueError, match=r"train_stacked: `key` must be one PRNG key"):
        pc.train_stacked(Bandit(), None, key=jax.random.split(jax.random.key(0), 2), config=cfg)
    with pytest.raises(TypeError, match=r"train_stacked: `env` must follow Brax's Env protocol"):
        pc.train_stacked(object(), None, key=jax.random.key(0), config=cfg)
    with pytest.raises(TypeError, match=r"StackedConfig: `pretrained_learning_rate` must be a "
                       r"real number, got str"):
        pc.StackedConfig(pretrained_learning_rate="1e-5")


def test_resuming_another_trainings_checkpoint_is_refused(tmp_path):
    sym = pc.GaussianSymbols(1)

    def run(program, n, **kw):
        cfg = pc.TrainConfig(iterations=n, checkpoint_dir=str(tmp_path), **SMALL, **kw)
        return pc.train(Bandit(), program, symbols=sym, key=jax.random.key(0), config=cfg,
                        network=Free())

    run(lambda s: s + 1.0, 1)
    for program, kw in [(lambda s: s + 2.0, {}),  # same name and code shape, other constant
                        (lambda s: s + 1.0, {"learning_rate": 2e-3})]:
        with pytest.raises(ValueError, match=r"train: .*ckpt_1\.msgpack was written by a "
                           r"different training .*refusing to resume"):
            run(program, 2, **kw)
    state, hist = run(lambda s: s + 1.0, 2)  # the same training resumes (1 more iteration)
    assert int(state.step) == 2 and hist["iteration"].tolist() == [2]


def _vae_setup():
    cfg = pc.VAEConfig(latent_dim=1, steps=4, batch_size=2, conv_features=(2,), hidden=4,
                       learning_rate=1e38)
    return cfg, jnp.linspace(0.0, 1.0, 4 * 8 * 8).reshape((4, 8, 8, 1))


@pytest.mark.slow  # ~3-10 s on 2 cores (compiles the conv VAE)
def test_beta_vae_stops_on_divergence():
    cfg, frames = _vae_setup()
    with pytest.raises(ValueError, match=r"train_beta_vae: training diverged: .* in iteration"):
        pc.train_beta_vae(frames, key=jax.random.key(0), config=cfg)


def test_beta_vae_checks_arguments_before_compiling():
    cfg, frames = _vae_setup()
    with pytest.raises(ValueError, match=r"train_beta_vae: `obs` must be finite"):
        pc.train_beta_vae(frames.at[0, 0, 0, 0].set(jnp.nan), key=jax.random.key(0), config=cfg)
    with pytest.raises(ValueError, match=r"train_beta_vae: `key` must be one PRNG key"):
        pc.train_beta_vae(frames, key=jax.random.split(jax.random.key(0), 2), config=cfg)
    with pytest.raises(TypeError, match=r"VAEConfig: `steps` must be an int, got str"):
        pc.VAEConfig(steps="10")
