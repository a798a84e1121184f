"""perceptor-gridworld's environment overrides: scaling, ablation switch, bad values refused."""

import pytest

from benchmarks.suites import perceptor_gridworld as grid


def test_defaults_and_scaling(monkeypatch):
    for k in ("PC_GRID_ITERS_SCALE", "PC_GRID_RECON", "PC_GRID_ABLATION",
              "PC_GRID_EPISODES", "PC_GRID_POSE_LR_DIV", "PC_GRID_RECON_CW",
              "PC_GRID_REFINE_STEPS"):
        monkeypatch.delenv(k, raising=False)
    quick = grid._settings(True)
    assert quick["it_ff"] == 0 and quick["it_wood_ff"] == 0
    assert quick["recon"] == grid.RECON
    assert quick["pose_lr_div"] == 30.0
    # The learning rule is the library's: no per-task discount or entropy settings remain.
    assert not {"gamma", "gamma_cw", "entropy", "entropy_cw"} & set(quick)
    cfg = grid._config(quick, 5, autoencode=True, length=12, lr=1e-3)
    assert (cfg.gamma, cfg.entropy_coef) == (grid.TrainConfig().gamma,
                                             grid.TrainConfig().entropy_coef)
    assert quick["recon_cw"] == grid.RECON_CW
    monkeypatch.setenv("PC_GRID_RECON_CW", "30")
    assert grid._settings(True)["recon_cw"] == 30 and grid._settings(True)["recon"] == grid.RECON
    monkeypatch.delenv("PC_GRID_RECON_CW")
    monkeypatch.setenv("PC_GRID_ITERS_SCALE", "0.5")
    half = grid._settings(False)
    assert half["it_pose"] == grid._base_settings(False)["it_pose"] // 2
    assert half["eval_episodes"] == grid._base_settings(False)["eval_episodes"]
    monkeypatch.setenv("PC_GRID_EPISODES", "128")
    assert grid._settings(True)["n"] == 128
    assert quick["refine_steps"] == 300 and grid._base_settings(False)["refine_steps"] == 2000
    monkeypatch.setenv("PC_GRID_REFINE_STEPS", "77")
    assert grid._settings(True)["refine_steps"] == 77


def test_ablation_switch_adds_the_feedforward_runs_to_quick(monkeypatch):
    monkeypatch.setenv("PC_GRID_ABLATION", "1")
    s = grid._settings(True)
    assert s["it_ff"] == s["it_pose"] > 0 and s["it_wood_ff"] == s["it_wood"] > 0


@pytest.mark.parametrize("name,value", [("PC_GRID_ITERS_SCALE", "0"),
                                        ("PC_GRID_EPISODES", "0"),
                                        ("PC_GRID_POSE_LR_DIV", "0.5"),
                                        ("PC_GRID_ABLATION", "yes"),
                                        ("PC_GRID_RECON_CW", "-1"),
                                        ("PC_GRID_REFINE_STEPS", "0"),
                                        ("PC_GRID_REFINE_STEPS", "1.5")])
def test_bad_overrides_are_refused(monkeypatch, name, value):
    monkeypatch.setenv(name, value)
    with pytest.raises(ValueError, match=name):
        grid._settings(True)
