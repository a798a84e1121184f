"""benchmarks.cartpole_long's `--set` sizes (issue 26): defaults per mode, overrides, refusals."""

import pytest

from benchmarks import cartpole_long


def test_sizes_per_mode_and_overrides():
    assert cartpole_long._sizes(True, None, None) == dict(episodes=16, length=100,
                                                          feat=(8, 16, 16), hidden=64)
    full = cartpole_long._sizes(False, None, None, ["feat=4,8", "hidden=32"])
    assert full == dict(episodes=32, length=200, feat=(4, 8), hidden=32)
    # --episodes / --length win over --set (they are the older spelling of the same sizes).
    assert cartpole_long._sizes(True, 7, None, ["episodes=3", "length=50"])["episodes"] == 7
    assert cartpole_long._sizes(True, None, None, ["length=50"])["length"] == 50


@pytest.mark.parametrize("item,message", [("lr=1e-3", "no setting 'lr'"),
                                          ("feat=8,x", "'feat' expects a comma list of ints"),
                                          ("hidden=0", "'hidden' must be >= 1"),
                                          ("episodes=2.5", "expects an integer")])
def test_bad_settings_are_refused_before_training(tmp_path, capsys, item, message):
    with pytest.raises(SystemExit):
        cartpole_long.main([str(tmp_path / "run"), "--quick", "--set", item])
    assert message in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


def test_the_perceptor_benchmarks_read_no_environment_variable():
    import inspect

    from benchmarks import gridworld_long
    from benchmarks.suites import perceptor_cartpole, perceptor_gridworld, perceptor_zoo

    for mod in (cartpole_long, gridworld_long, perceptor_cartpole, perceptor_gridworld,
                perceptor_zoo):
        src = inspect.getsource(mod)
        assert "os.environ" not in src and "getenv(" not in src, mod.__name__
    assert set(perceptor_cartpole.SETTINGS) == set(perceptor_cartpole.QUICK)
    assert perceptor_cartpole.SETTINGS["iters"].full == perceptor_cartpole.FULL["iters"]
