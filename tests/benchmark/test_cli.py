import json
import subprocess
import sys


from resbench.cli import main
from resbench.records import load_record

SHORT = ["--set", "task.episode_seconds=1.0", "--set", "method.demos.n=4"]


def test_unknown_task_method_engine_exit_2_with_suggestions(capsys):
    assert main(["run", "block-insertoin", "promp"]) == 2
    assert "Did you mean 'block-insertion" in capsys.readouterr().err
    assert main(["run", "block-insertion", "prmop"]) == 2
    assert "Did you mean 'promp'" in capsys.readouterr().err
    assert main(["run", "block-insertion", "promp", "--backend", "pybulet"]) == 2
    assert "Did you mean 'pybullet'" in capsys.readouterr().err


def test_bad_override_exit_2(capsys):
    assert main(["run", "block-insertion", "promp", "--set", "task.clearence=0.003"]) == 2
    assert "Did you mean clearance" in capsys.readouterr().err
    assert main(["run", "block-insertion", "promp", "--set", "clearance=0.003"]) == 2
    assert "task.FIELD=VALUE" in capsys.readouterr().err


def test_run_writes_a_valid_record_and_a_rerun_skips_it(tmp_path, capsys):
    args = ["run", "block-insertion", "promp", "--backend", "pybullet", "--seeds", "0",
            "--episodes", "2", "--out", str(tmp_path)] + SHORT
    assert main(args) == 0
    out = capsys.readouterr()
    assert "| seed | episodes | success |" in out.out
    [path] = list(tmp_path.rglob("*.json"))
    rec = load_record(path)
    assert rec["cell"]["task"] == "block-insertion-v1"
    assert rec["backend"]["name"] == "pybullet" and rec["backend"]["version"] == "3.2.7"
    assert len(rec["episodes"]) == 2 and rec["task"]["config"]["episode_seconds"] == 1.0
    assert all(e["length"] == 10 for e in rec["episodes"])
    mtime = path.stat().st_mtime_ns
    assert main(args) == 0
    assert "record exists, skipped" in capsys.readouterr().err
    assert path.stat().st_mtime_ns == mtime


def test_demos_command_writes_npz_and_json(tmp_path, capsys):
    assert main(["demos", "block-insertion", "--n", "3", "--out", str(tmp_path)]) == 0
    npz = list(tmp_path.glob("*.npz"))
    meta = json.loads(next(tmp_path.glob("*.json")).read_text())
    assert len(npz) == 1 and meta["n"] == 3 and meta["task"] == "block-insertion-v1"


def test_python_dash_m_resbench_works():
    out = subprocess.run([sys.executable, "-m", "resbench", "list"], capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0 and "block-insertion-v1" in out.stdout


def test_sweep_of_real_cells_then_table(tmp_path, capsys):
    """A tiny real sweep (two promp cells) on the local executor, then the scored table."""
    spec = tmp_path / "sweep.toml"
    spec.write_text(
        'tasks = ["block-insertion"]\nmethods = ["promp"]\nbackends = ["pybullet"]\n'
        'seeds = [0, 1]\nepisodes = 1\n'
        '[overrides.task]\nepisode_seconds = 1.0\n[overrides.method.demos]\nn = 4\n')
    out = tmp_path / "runs"
    assert main(["sweep", "run", str(spec), "--out", str(out), "--workers", "2"]) == 0
    records = sorted(out.rglob("seed*.json"))
    assert [p.parent.name for p in records] == ["pybullet", "pybullet"]
    assert all(p.parent.parent.parent.name == "block-insertion-v1" for p in records)
    capsys.readouterr()
    assert main(["table", str(out)]) == 0
    table = capsys.readouterr().out
    assert "block-insertion-v1" in table and "promp" in table
    assert main(["sweep", "plan", str(spec), "--out", str(out)]) == 0
    assert "2 of 2 cells have valid records; 0 to run" in capsys.readouterr().out


def test_video_of_one_episode_on_pybullet(tmp_path):
    import cv2
    video = tmp_path / "ep.mp4"
    assert main(["run", "block-insertion", "promp", "--seeds", "0", "--episodes", "1",
                 "--out", str(tmp_path / "runs"), "--video", str(video)] + SHORT) == 0
    cap = cv2.VideoCapture(str(video))
    frames = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    ok, frame = cap.read()
    cap.release()
    assert frames == 11 and ok and frame.std() > 5  # reset frame + 10 steps, not a blank image


def test_checkpoints_under_out_are_not_read_as_records(tmp_path, capsys):
    out = tmp_path / "runs"
    assert main(["run", "block-insertion", "residual-variance-gate", "--episodes", "1",
                 "--out", str(out), "--set", "task.episode_seconds=1.0",
                 "--set", "method.eval_every=1", "--set", "method.eval_episodes=1",
                 "--set", "method.learning_starts=2", "--set", "method.batch_size=4",
                 "--set", "method.demos.n=4", "--set", "method.variance_gate_eps=1.0"]) == 2
    capsys.readouterr()
    assert main(["run", "block-insertion", "residual-variance-gate", "--episodes", "1",
                 "--out", str(out), "--set", "task.episode_seconds=1.0",
                 "--set", "method.eval_every=1", "--set", "method.eval_episodes=1",
                 "--set", "method.learning_starts=2", "--set", "method.batch_size=4",
                 "--set", "method.demos.n=4"]) == 0
    assert list((out / ".work").rglob("*.json"))          # a checkpoint was written
    capsys.readouterr()
    assert main(["table", str(out), "--budgets", "1"]) == 0
    captured = capsys.readouterr()
    assert "skipped" not in captured.err and "residual-variance-gate" in captured.out
