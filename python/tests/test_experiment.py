"""The Ray driver's run-folder rule (rmi_gym/experiment.py, as the Rust side's): resume from a
checkpoint, else start over keeping the attempts' history; a finished run's done file. The
driver on a real Ray cluster is tested end to end by tests/experiment.rs."""

import importlib.util
import json
import os
import pathlib

# By path: the driver needs no compiled module, and this tests the source tree's copy.
_SRC = pathlib.Path(__file__).resolve().parents[1] / "rmi_gym" / "experiment.py"
_spec = importlib.util.spec_from_file_location("rmi_experiment_driver", _SRC)
driver = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(driver)


def test_a_run_without_checkpoint_starts_over_and_one_with_a_checkpoint_resumes(tmp_path):
    run = tmp_path / "seed-0"
    assert driver.begin_attempt(str(run)) == (False, 1)
    (run / "eval.csv").write_text("episode,total_reward,placement_error,success,steps\n")
    # Killed before its first checkpoint: the folder is emptied, the history kept.
    assert driver.begin_attempt(str(run)) == (False, 2)
    assert not (run / "eval.csv").exists()
    (run / "checkpoint").mkdir()
    (run / "checkpoint" / "state.json").write_text("{}")
    (run / "eval.csv").write_text("kept")
    assert driver.begin_attempt(str(run)) == (True, 3)
    assert (run / "eval.csv").read_text() == "kept"
    lines = (run / "attempts.log").read_text().splitlines()
    assert [l.split(":")[0] for l in lines] == ["attempt 1", "attempt 2", "attempt 3"]
    assert lines[2].endswith("resume=true")


def test_done_is_written_whole(tmp_path):
    driver.write_done(str(tmp_path), 12.5, 2, True)
    assert json.loads((tmp_path / "done").read_text()) == {
        "wall_seconds": 12.5,
        "attempts": 2,
        "resumed": True,
    }
    assert os.listdir(tmp_path) == ["done"]
