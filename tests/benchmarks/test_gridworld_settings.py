"""perceptor-gridworld's `--set` settings: scaling, ablation switch, bad values refused, and no
environment variable read (issue 26)."""

import pytest

from benchmarks._settings import resolve
from benchmarks.suites import perceptor_gridworld as grid


def _sized(quick, **overrides):
    return grid._settings(quick, resolve("perceptor-gridworld", grid.SETTINGS, quick=quick,
                                         overrides=[(k, str(v)) for k, v in overrides.items()]))


def test_defaults_and_scaling(monkeypatch):
    monkeypatch.setenv("PC_GRID_RECON_CW", "30")  # ignored: settings are arguments now
    quick = grid._settings(True)
    assert quick["it_ff"] == 0 and quick["it_wood_ff"] == 0
    assert quick["recon"] == grid.RECON and quick["recon_cw"] == grid.RECON_CW
    assert quick["pose_lr_div"] == 30.0
    # The learning rule is the library's: no per-task discount or entropy settings remain.
    assert not {"gamma", "gamma_cw", "entropy", "entropy_cw"} & set(quick)
    cfg = grid._config(quick, 5, autoencode=True, length=12, lr=1e-3)
    assert (cfg.gamma, cfg.entropy_coef) == (grid.TrainConfig().gamma,
                                             grid.TrainConfig().entropy_coef)
    cw = _sized(True, recon_cw=30)
    assert cw["recon_cw"] == 30 and cw["recon"] == grid.RECON
    half = _sized(False, iters_scale=0.5)
    assert half["it_pose"] == grid._base_settings(False)["it_pose"] // 2
    assert half["eval_episodes"] == grid._base_settings(False)["eval_episodes"]
    assert _sized(True, episodes=128)["n"] == 128
    assert grid._settings(False)["n"] == 128 and grid._settings(False)["it_ff"] > 0
    assert _sized(True, refine_steps=77)["refine_steps"] == 77
    assert grid._settings(False)["refine_steps"] == 2000


def test_ablation_switch_adds_the_feedforward_runs_to_quick():
    s = _sized(True, ablation="true", collect_wood="true")
    assert s["it_ff"] == s["it_pose"] > 0 and s["it_wood_ff"] == s["it_wood"] > 0
    assert _sized(False, ablation="false")["it_ff"] == 0


def test_collect_wood_is_full_modes_unless_asked_for():
    quick = _sized(True)
    assert quick["it_pose"] > 0 and quick["it_wood"] == quick["it_wood_pg"] == 0
    assert _sized(True, collect_wood="true")["it_wood"] > 0
    full = grid._settings(False)
    assert full["it_wood"] == 1500 and full["it_wood_pg"] == 1500
    # with collect wood off, the ablation adds only go to pose's feedforward run
    s = _sized(True, ablation="true")
    assert s["it_ff"] == s["it_pose"] and s["it_wood_ff"] == 0


@pytest.mark.parametrize("name,value,match", [("iters_scale", "0", "> 0"),
                                              ("episodes", "0", ">= 1"),
                                              ("pose_lr_div", "0.5", ">= 1"),
                                              ("ablation", "maybe", "true/false"),
                                              ("recon_cw", "-1", ">= 0"),
                                              ("refine_steps", "0", ">= 1"),
                                              ("refine_steps", "1.5", "integer"),
                                              ("gamma", "0.5", "no setting")])
def test_bad_settings_are_refused(name, value, match):
    with pytest.raises(ValueError, match=f"{name}.*{match}|{match}.*{name}"):
        _sized(True, **{name: value})


@pytest.mark.parametrize("item,message", [("gamma=0.5", "no setting 'gamma'"),
                                          ("recon=-1", "'recon' must be >= 0"),
                                          ("episodes", "key=value")])
def test_the_long_runner_takes_the_suites_settings(tmp_path, capsys, item, message):
    from benchmarks import gridworld_long

    with pytest.raises(SystemExit):
        gridworld_long.main([str(tmp_path), "--quick", "--set", item])
    assert message in capsys.readouterr().err
    assert not (tmp_path / "seed.json").exists()  # refused before anything ran
