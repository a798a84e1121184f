"""benchmarks.gridworld_long: a run cut by its wall budget resumes where it stopped."""

import csv
import json

import pytest

from benchmarks import gridworld_long


def _iterations(path):
    with path.open() as f:
        return [int(r["iteration"]) for r in csv.DictReader(f)]


@pytest.mark.parametrize("flag,value", [("--pose-iters", "0"), ("--episodes", "-2"),
                                        ("--budget-s", "0"), ("--refine-steps", "-1")])
def test_bad_arguments_are_refused(tmp_path, capsys, flag, value):
    with pytest.raises(SystemExit):
        gridworld_long.main([str(tmp_path), "--quick", flag, value])
    assert flag in capsys.readouterr().err


def test_resuming_with_another_seed_is_refused(tmp_path, capsys):
    (tmp_path / "seed.json").write_text(json.dumps({"seed": 1}))
    with pytest.raises(SystemExit):
        gridworld_long.main([str(tmp_path), "--quick", "--seed", "2"])
    err = capsys.readouterr().err
    assert "--seed 2" in err and "seed 1" in err
    assert json.loads((tmp_path / "seed.json").read_text()) == {"seed": 1}


@pytest.mark.slow
def test_budgeted_run_resumes_to_a_contiguous_curve_and_one_checkpoint(tmp_path):
    args = [str(tmp_path), "--quick", "--pose-iters", "50", "--cw-iters", "25", "--episodes",
            "4", "--eval-episodes", "8", "--pg-iters", "25", "--refine-steps", "3"]
    # A budget spent at the first chunk: one checkpoint at 25, curve 1..25, exit code 3.
    assert gridworld_long.main([*args, "--budget-s", "1e-3"]) == 3
    assert [p.name for p in (tmp_path / "pose").glob("ckpt_*")] == ["ckpt_25.msgpack"]
    assert _iterations(tmp_path / "pose" / "curve.csv") == list(range(1, 26))
    assert not (tmp_path / "cw").exists()
    # Resumed: pose 26..50 appended, older checkpoint pruned, then collect wood and the summary.
    assert gridworld_long.main(args) == 0
    assert [p.name for p in (tmp_path / "pose").glob("ckpt_*")] == ["ckpt_50.msgpack"]
    assert _iterations(tmp_path / "pose" / "curve.csv") == list(range(1, 51))
    assert _iterations(tmp_path / "cw" / "curve.csv") == list(range(1, 26))
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["go_to_pose"]["iterations"] == 50
    assert set(summary["collect_wood"]["accuracy"]) == {"x", "y", "alpha", "x_w", "y_w"}
    assert (tmp_path / "curves.png").stat().st_size > 0
    assert (tmp_path / "generated_joint.png").stat().st_size > 0
    for task in ("go_to_pose", "collect_wood"):
        rep = summary[task]["reperception"]
        assert 0 <= rep[f"refined_reperceived_position_agreement[{task}]"] <= 1
        assert 0 <= rep[f"rendered_reperceived_all_agreement[{task}]"] <= 1
    assert _iterations(tmp_path / "pg" / "curve.csv") == list(range(1, 26))
    pg = summary["go_to_pose_policy_gradients"]
    assert pg["iterations"] == 25 and pg["episodes"] == 4 and pg["env_steps_total"] >= 25 * 4
    # Once done, a rerun trains nothing more and rewrites the same summary.
    assert gridworld_long.main(args) == 0
    assert _iterations(tmp_path / "pose" / "curve.csv") == list(range(1, 51))
